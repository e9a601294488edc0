"""The comparison tables, ours beside the paper's, built from run and evaluation artifacts.

Each table is a ``PairedTable``: rows of label cells and value cells, every value cell a
pair (ours, paper). Markdown, LaTeX and the terminal show ``ours (paper)`` in one cell;
the CSV has one column for ours and one (``*_paper``) for the paper's value. A ``*``
marks a value beyond its bound. The paper's values come from
``himpc_cli/report/paper_reference.py``; the paper's simulation is the authors' V-REP
model, so the comparison is of trends (who wins, which bounds hold, ratios).

Rows are per run and controller key (``RunInfo.key``: a feedback variant such as
``himpc+tip`` is its own row, with no paper value); the ``Flags`` column names what a
reader must know (rejected commands, stopped at the cap, fallbacks, bounds unknown).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from himpc_cli.comparison.gather import CONTROL_LABELS, ROLE_LABELS, RunInfo
from himpc_cli.comparison.status_counts import globalisation, is_legacy, upgrade_counts
from himpc_cli.report.paper_reference import (
    CIRCLE_WEIGHTS,
    FIG4_SIGMA_P_LOWER_WITH_HIMPC,
    FIG4_SIGMA_TAU_MEAN_NORM,
    TABLE_I,
    TABLE_II,
    TABLE_II_BOUNDS,
    TABLE_V,
    TABLE_V_NA,
)
from himpc_cli.report.tables import Table
from himpc_cli.tracking.metrics import STATUS_CLASSES, group_messages

__all__ = [
    "CONTROL_LABELS",
    "PairedTable",
    "Value",
    "fig4_table",
    "solver_table",
    "table_i",
    "table_ii",
    "table_v",
    "trends_table",
    "weights_notes",
]

AXES = ("x", "y", "z")
MOTOR_LABELS = {
    "roll": "Roll",
    "elbow1": "Elbow 1",
    "elbow2": "Elbow 2",
    "pitch": "Pitch",
    "yaw": "Yaw",
}
PAPER_BOUNDS = TABLE_II_BOUNDS
PAPER_PATHS = {"circle": (0.015, 60.0), "square": (0.020, 75.0), "circle10": (0.010, None)}
TREND_NOTE = (
    "Each cell: ours (paper). The paper's numbers are from the authors' V-REP "
    "simulation (Table V: their real robot), not this DART model: compare trends "
    "(who wins, which bounds hold, ratios), not identical numbers."
)


@dataclass
class Value:
    """One numeric cell: our value and the paper's, each possibly marked (beyond bound)."""

    ours: float | str | None
    paper: float | str | None = None
    ours_mark: bool = False
    paper_mark: bool = False


@dataclass
class PairedTable:
    """A table whose value cells pair our value with the paper's."""

    title: str
    labels: list[str]
    """Header of the label columns."""
    values: list[str]
    """Header of the value columns."""
    rows: list[tuple[list[str], list[Value]]] = field(default_factory=list)
    digits: int = 2
    note: str = ""
    """What this table's numbers are (window, units, sources)."""
    csv_names: list[str] | None = None
    """Machine-friendly names of the value columns in the CSV (default ``values``)."""
    caveat: str = TREND_NOTE
    """How to read ours beside the paper's (empty: no paper values): shown under the
    table on its own (its files, the terminal); a report states it once at its head."""

    def _fmt(self, value: float | str | None, mark: bool) -> str:
        if value is None:
            return "–"
        text = f"{value:.{self.digits}f}" if isinstance(value, float | int) else str(value)
        return text + ("*" if mark else "")

    def display(self, caveat: bool = True) -> Table:
        """The table for Markdown, LaTeX and the terminal; its note is the caveat (unless
        ``caveat`` is false: a report that states it once) and then ``note``."""
        parts = [self.caveat, self.note] if caveat else [self.note]
        text = " ".join(p.strip() for p in parts if p.strip())
        table = Table(self.title, [*self.labels, *self.values], note=text)
        for labels, values in self.rows:
            cells: list[str | float | None] = list(labels)
            for v in values:
                ours = self._fmt(v.ours, v.ours_mark)
                cells.append(
                    ours if v.paper is None else f"{ours} ({self._fmt(v.paper, v.paper_mark)})"
                )
            table.rows.append(cells)
        return table

    def csv_table(self) -> Table:
        names = self.csv_names or self.values
        header = list(self.labels)
        for name in names:
            header += [name, f"{name}_paper"]
        marks = any(v.ours_mark or v.paper_mark for _, vs in self.rows for v in vs)
        if marks:
            header += ["beyond_bound", "beyond_bound_paper"]
        table = Table(self.title, header, digits=6)
        for labels, values in self.rows:
            cells: list[str | float | None] = list(labels)
            for v in values:
                cells += [v.ours, v.paper]
            if marks:
                cells += [
                    " ".join(n for n, v in zip(names, values, strict=True) if v.ours_mark),
                    " ".join(n for n, v in zip(names, values, strict=True) if v.paper_mark),
                ]
            table.rows.append(cells)
        return table

    def files(self, stem: str) -> dict[str, bytes]:
        shown = self.display()
        return {
            f"{stem}.csv": self.csv_table().to_csv().encode(),
            f"{stem}.md": shown.to_markdown().encode(),
            f"{stem}.tex": shown.to_latex().encode(),
        }


def _f(value: Any) -> float | None:
    return None if value is None else float(value)


def _path_note(runs: list[RunInfo]) -> str:
    differing = []
    for run in runs:
        size, duration = PAPER_PATHS.get(run.role, (None, None))
        p = run.path
        if (size is not None and abs(float(p.get("size", 0)) - size) > 1e-9) or (
            duration is not None and abs(float(p.get("duration", 0)) - duration) > 1e-9
        ):
            differing.append(f"{run.run_id} ({run.path_label()})")
    if not differing:
        return ""
    return (
        " Paths differing from the paper's (size or T), so their paper values are "
        "those of the paper's path: " + "; ".join(differing) + "."
    )


# ----------------------------------------------------------------- Table I
def table_i(evaluation: dict[str, Any], model_id: str) -> list[tuple[str, PairedTable]]:
    """Table I(a) kinematic RMSE per axis (mm) and I(b) torque RMSE per motor (N·m), train
    and test, from an evaluation artifact's ``metrics.json``."""
    out = []
    for name, letter, unit in (("kinematic", "a", "mm"), ("dynamic", "b", "N·m")):
        group = evaluation.get(name)
        if not group:
            continue
        labels = list(group.get("labels", []))
        what = "kinematic model" if name == "kinematic" else "dynamic model"
        table = PairedTable(
            f"Table I({letter}): RMSE ({unit}) of the BNN {what} (model {model_id})",
            [""],
            labels,
            digits=3,
            csv_names=[f"rmse_{label.lower().replace(' ', '')}" for label in labels],
        )
        paper = TABLE_I.get(name, {})
        for split, key in (
            ("Train set", "rmse_train"),
            ("Test set", "rmse_test"),
            ("All data", "rmse_all"),
        ):
            ours = group.get(key)
            if ours is None:
                continue
            ref = paper.get(split, {})
            table.rows.append(
                (
                    [split],
                    [
                        Value(float(v), _f(ref.get(label)))
                        for v, label in zip(ours, labels, strict=True)
                    ],
                )
            )
        out.append((f"table_I_{name}", table))
    return out


# ----------------------------------------------------------------- selection
def _pick(runs: list[RunInfo], role: str, key: str) -> list[RunInfo]:
    return [r for r in runs if r.role == role and r.key == key]


def _keys(runs: list[RunInfo], kinds: tuple[str, ...]) -> list[str]:
    """Controller keys among ``runs`` of the given kinds: each plain kind, then its
    variants (sorted)."""
    present = {r.key for r in runs}
    out = []
    for kind in kinds:
        out += [kind] if kind in present else []
        out += sorted(k for k in present if k.startswith(kind + "+"))
    return out


def _flags(run: RunInfo) -> str:
    return "; ".join(run.flags())


def _motor_labels(run: RunInfo) -> list[str]:
    return [MOTOR_LABELS.get(m, m) for m in run.metrics.get("motors", [])]


# ----------------------------------------------------------------- Table II
def execution_cells(m: dict[str, Any], paper: dict[str, Any]) -> list[Value]:
    """T, T_act, s̄, mean and max |e| per axis of a run's metrics ``m`` beside the paper's
    row ``paper`` (Tables II(a) and IV(a))."""
    pm, px = paper.get("err_mean", {}), paper.get("err_max", {})
    return [
        Value(_f(m.get("T")), _f(paper.get("T"))),
        Value(
            _f(m.get("T_act")) if m.get("T_act") is not None else "stopped", _f(paper.get("T_act"))
        ),
        Value(_f(m.get("s_mean")), _f(paper.get("s_mean"))),
        *[Value(_f(m["err_mean_mm"].get(x)), _f(pm.get(x))) for x in AXES],
        *[Value(_f(m["err_max_mm"].get(x)), _f(px.get(x))) for x in AXES],
    ]


def table_ii(runs: list[RunInfo]) -> tuple[PairedTable, PairedTable] | None:
    """Table II(a) and II(b): MPC 1 vs Hi-MPC (and their feedback variants, no paper
    value) on the circle and the square."""
    keys = _keys(runs, ("primary", "himpc"))
    chosen = [
        (role, r) for role in ("circle", "square") for k in keys for r in _pick(runs, role, k)
    ]
    if not chosen:
        return None
    a = PairedTable(
        "Table II(a): execution time, scaling and tip errors (mm)",
        ["Shape", "Control", "Run", "Flags"],
        ["T (s)", "T_act (s)", "s̄", "∣ε̄_P∣ x", "y", "z", "∣ε_P∣max x", "y", "z"],
        csv_names=[
            "T_s",
            "T_act_s",
            "s_mean",
            *[f"err_mean_{a}_mm" for a in AXES],
            *[f"err_max_{a}_mm" for a in AXES],
        ],
    )
    motors = _motor_labels(chosen[0][1])
    b = PairedTable(
        "Table II(b): max |θ̇| (rad/s) and max |τ| (N·m) per motor; * beyond the bound",
        ["Shape", "Control", "Run", "Flags"],
        ["θ̇ bound", *motors, "τ bound", *motors],
        csv_names=[
            "vel_bound",
            *[f"vel_max_{m}" for m in motors],
            "tau_bound",
            *[f"tau_max_{m}" for m in motors],
        ],
    )
    for role, run in chosen:
        m = run.metrics
        paper = TABLE_II.get((role, run.key), {})
        labels = [ROLE_LABELS[role], run.label, run.run_id, _flags(run)]
        a.rows.append((labels, execution_cells(m, paper)))
        vb, tb = m["velocity_bound"], m["torque_bound"]
        pv, pt = paper.get("vel_max", {}), paper.get("tau_max", {})
        vel = [
            Value(
                float(v),
                _f(pv.get(label)),
                v > bound,
                (pv.get(label) or 0.0) > PAPER_BOUNDS["velocity"],
            )
            for v, bound, label in zip(m["vel_max"], vb, motors, strict=True)
        ]
        tau = [
            Value(
                float(v),
                _f(pt.get(label)),
                v > bound,
                (pt.get(label) or 0.0) > PAPER_BOUNDS["torque"],
            )
            for v, bound, label in zip(m["tau_max"], tb, motors, strict=True)
        ]
        b.rows.append(
            (
                labels,
                [
                    Value(f"±{max(vb):g}", f"±{PAPER_BOUNDS['velocity']:g}" if paper else None),
                    *vel,
                    Value(f"±{max(tb):g}", f"±{PAPER_BOUNDS['torque']:g}" if paper else None),
                    *tau,
                ],
            )
        )
    note = _path_note([r for _, r in chosen])
    a.note += " Errors over the error window (initial positioning excluded)." + note
    b.note += (
        " Measured velocities and noiseless motor torques over every tracking step "
        "(initial positioning included); solver failures and fallbacks: the solver "
        "status table." + note
    )
    return a, b


# ----------------------------------------------------------------- solver status
ALWAYS_SHOWN = ("converged", "max_iter")
"""Status columns of the solver table shown even when no run has such a step (the other
classes only where some run has one)."""
STATUS_LABELS = {
    "converged": "converged",
    "max_iter": "max iter",
    "line_search_exhausted": "line search exhausted",
    "trust_region_collapsed": "trust region collapsed",
    "qp_failed": "QP failed",
    "non_finite": "non-finite",
    "solver_failed": "solver failed",
    "raised": "raised",
    "skipped": "skipped",
    "other": "other",
}
"""Column label of each ``STATUS_CLASSES`` key."""


def _primary_budget(run: RunInfo) -> str:
    """The primary's SQP iterations per step of a run's resolved config, ``N (+M)`` with
    the extra iterations allowed while infeasible (``?``: not recorded)."""
    if run.controller == "pinv":
        return "–"
    solver = ((run.config.get("controller") or {}).get("primary") or {}).get("solver") or {}
    if "max_iterations" not in solver:
        return "?"
    extra = int(solver.get("extra_iterations_infeasible") or 0)
    return f"{int(solver['max_iterations'])}" + (f" (+{extra})" if extra else "")


def solver_table(runs: list[RunInfo]) -> PairedTable | None:
    """Per run: tracking steps by solver status class per MPC (``SolveStatus``; older
    metrics read through ``status_counts.upgrade_counts``), the primary's fixed SQP
    budget per step, fallbacks, clamped and rejected commands (no paper values: the
    paper reports none)."""
    if not runs:
        return None
    counts: list[dict[str, dict[str, Any] | None] | None] = []
    legacy = []
    for run in runs:
        status = run.metrics.get("solver_status")
        if status is None:
            counts.append(None)
            continue
        per_mpc: dict[str, dict[str, Any] | None] = {}
        for mpc in ("primary", "secondary"):
            c = status.get(mpc)
            if c is not None and is_legacy(c):
                legacy.append(f"{run.run_id} {mpc}")
            per_mpc[mpc] = None if c is None else upgrade_counts(c, globalisation(run.config, mpc))
        counts.append(per_mpc)
    shown = {
        mpc: [
            k
            for k in STATUS_CLASSES
            if k in ALWAYS_SHOWN or any(c and c.get(mpc) and int(c[mpc].get(k, 0)) for c in counts)
        ]
        for mpc in ("primary", "secondary")
    }
    values, names = (
        ["steps", "primary SQP iterations/step (by design)"],
        ["steps", "primary_budget"],
    )
    for mpc in ("primary", "secondary"):
        values += [f"{mpc}: {STATUS_LABELS[k]}" for k in shown[mpc]]
        names += [f"{mpc}_{k}" for k in shown[mpc]]
    values += ["fallbacks", "clamped", "rejected"]
    names += ["fallbacks", "clamped", "rejected"]
    table = PairedTable(
        "Solver status: tracking steps by MPC status class, fallbacks, "
        "clamped and backend-rejected commands",
        ["Path", "Control", "Run", "Flags"],
        values,
        digits=0,
        csv_names=names,
        caveat="",
    )
    details = []
    for run, per_mpc in zip(runs, counts, strict=True):
        m = run.metrics
        cells = [Value(run.n_commands), Value(_primary_budget(run))]
        for mpc in ("primary", "secondary"):
            c = None if per_mpc is None else per_mpc[mpc]
            if per_mpc is None:
                cells += [Value("?") for _ in shown[mpc]]
            elif c is None:
                cells += [Value(None) for _ in shown[mpc]]
            else:
                cells += [Value(int(c.get(k, 0))) for k in shown[mpc]]
                for what, key in (("failed", "failure_messages"), ("other", "other_statuses")):
                    texts = group_messages(c.get(key) or {})
                    if texts:
                        details.append(
                            f"{run.run_id} {mpc} {what}: "
                            + "; ".join(f"{n}× '{t}'" for t, n in texts.items())
                        )
                viol = c.get("max_iter_violation")
                if viol and viol.get("n"):
                    details.append(
                        f"{run.run_id} {mpc} max_iter steps: constraint violation "
                        f"max {viol['max']:.3g}, median {viol['median']:.3g}"
                    )
        rejected = run.n_rejected
        cells += [
            Value(_int(m.get("fallbacks"))),
            Value(_int(m.get("clamped"))),
            Value("?" if rejected is None else int(rejected)),
        ]
        table.rows.append(([ROLE_LABELS[run.role], run.label, run.run_id, _flags(run)], cells))
    hidden = [
        STATUS_LABELS[k]
        for k in STATUS_CLASSES
        if k not in shown["primary"] and k not in shown["secondary"]
    ]
    if legacy:
        details.append(
            "Older metrics (before the status enum): "
            + ", ".join(legacy)
            + ": their line-search class is counted under the one status their MPC's "
            "globalisation ends with, their failures split by the kept texts"
        )
    table.note = (
        "Counts over the tracking steps, one column per status class: converged; max "
        "iter (iteration limit reached, not converged); line search exhausted (no step "
        "decreased the merit, last iterate kept); trust region collapsed (the radius fell "
        "below its minimum, last iterate kept); QP failed, non-finite (model output), "
        "solver failed (an nlpsol solver's own status), raised (a solver or model error): "
        "the failures, texts below (decimals shown as …; metrics.json keeps each text); "
        "skipped (secondary skipped after a failed primary); other (any unknown status, "
        "text below)."
        + (f" Classes with no step in any run are left out: {', '.join(hidden)}." if hidden else "")
        + " BY DESIGN the primary (MPC 1) runs a fixed budget of SQP iterations per "
        "control step (the 'primary SQP iterations/step' column: "
        "controller.primary.solver.max_iterations, '(+M)' more while its iterate is "
        "infeasible) and applies its feasible iterate (apply_unconverged): its "
        "tip-space part converges within that budget while the self-motion part, which "
        "the secondary optimises, would creep on; so 'primary: max iter' on (nearly) "
        "every step is the intended real-time iteration, not a failure. Fallbacks: steps "
        "not driven by the controller's nominal plan (Hi-MPC: the secondary's, MPC 1: "
        "the primary's). '–': the controller has no such MPC; '?': not recorded by this "
        "run." + (" " + " ".join(d + "." for d in details) if details else "")
    )
    return table


def _int(value: Any) -> int | str:
    return "?" if value is None else int(value)


# ----------------------------------------------------------------- Fig. 4
def fig4_table(runs: list[RunInfo]) -> PairedTable | None:
    """Mean σ_P and mean ‖σ_τ‖, MPC 1 vs Hi-MPC (and variants) on the 10 mm circle."""
    keys = _keys(runs, ("primary", "himpc"))
    chosen = [r for k in keys for r in _pick(runs, "circle10", k)]
    if not chosen:
        return None
    table = PairedTable(
        "Fig. 4 comparison: BNN uncertainty along the 10 mm circle",
        ["Control", "Run", "Flags"],
        ["mean σ_P x (mm)", "y", "z", "mean ‖σ_P‖ (mm)", "mean ‖σ_τ‖ (N·m)", "mean ‖e‖ (mm)"],
        digits=3,
        csv_names=[
            "sigma_p_mean_x_mm",
            "sigma_p_mean_y_mm",
            "sigma_p_mean_z_mm",
            "sigma_p_norm_mean_mm",
            "sigma_tau_norm_mean_Nm",
            "err_norm_mean_mm",
        ],
    )
    for run in chosen:
        m = run.metrics
        sp = m.get("sigma_p_mean_mm", {})
        table.rows.append(
            (
                [run.label, run.run_id, _flags(run)],
                [
                    *[Value(_f(sp.get(x))) for x in AXES],
                    Value(_f(m.get("sigma_p_norm_mean_mm"))),
                    Value(
                        _f(m.get("sigma_tau_norm_mean")), _f(FIG4_SIGMA_TAU_MEAN_NORM.get(run.key))
                    ),
                    Value(_f(m.get("err_norm_mean_mm"))),
                ],
            )
        )
    prim, him = _pick(chosen, "circle10", "primary"), _pick(chosen, "circle10", "himpc")
    if prim and him:

        def ratio(key: str) -> float | None:
            a, b = prim[-1].metrics.get(key), him[-1].metrics.get(key)
            return None if a is None or not b else float(a) / float(b)

        paper_ratio = FIG4_SIGMA_TAU_MEAN_NORM["primary"] / FIG4_SIGMA_TAU_MEAN_NORM["himpc"]
        table.rows.append(
            (
                ["ratio MPC 1 / Hi-MPC", "", ""],
                [
                    Value(None),
                    Value(None),
                    Value(None),
                    Value(ratio("sigma_p_norm_mean_mm")),
                    Value(ratio("sigma_tau_norm_mean"), paper_ratio),
                    Value(ratio("err_norm_mean_mm")),
                ],
            )
        )
    table.note += (
        " Paper: only the mean ‖σ_τ‖ is published (Sec. IV-A-2 text). Means over "
        "every tracking step." + _path_note(chosen)
    )
    return table


# ----------------------------------------------------------------- Table V
def table_v(
    runs: list[RunInfo], caveat: str = TREND_NOTE, real: bool = False
) -> PairedTable | None:
    """Hi-MPC (and variants) vs the pseudo-inverse controller: mean and max |e| per axis;
    ``caveat`` the report's (``real``: runs of the emulated real robot, whose layout
    passes ``real.REAL_NOTE``)."""
    keys = _keys(runs, ("pinv", "himpc"))
    chosen = [
        (role, r)
        for role in ("circle", "square", "circle10")
        for k in keys
        for r in _pick(runs, role, k)
    ]
    if not chosen:
        return None
    table = PairedTable(
        "Table V: tip errors (mm), Hi-MPC vs the classical pseudo-inverse "
        "controller, initial positioning excluded",
        ["Path", "Control", "Run", "Flags"],
        ["∣ε̄_P∣ x", "y", "z", "∣ε_P∣max x", "y", "z"],
        csv_names=[*[f"err_mean_{a}_mm" for a in AXES], *[f"err_max_{a}_mm" for a in AXES]],
        caveat=caveat,
    )
    for role, run in chosen:
        m = run.metrics
        paper = TABLE_V.get(run.key, {})
        label = "Classical" if run.key == "pinv" else run.label
        table.rows.append(
            (
                [ROLE_LABELS[role], label, run.run_id, _flags(run)],
                [
                    *[
                        Value(_f(m["err_mean_mm"].get(x)), _f(paper.get("err_mean", {}).get(x)))
                        for x in AXES
                    ],
                    *[
                        Value(_f(m["err_max_mm"].get(x)), _f(paper.get("err_max", {}).get(x)))
                        for x in AXES
                    ],
                ],
            )
        )
    source = (
        "The paper's Table V is of its real robot on a path it does not name; its "
        "values stand beside each path here for scale."
        if real
        else "The paper's Table V is from the REAL robot (the paper never ran the "
        "pseudo-inverse in simulation; its path is not named); its values stand "
        "beside every path here for scale only."
    )
    table.note = (
        source + " Errors over each run's error window; a run flagged 'rejected N of "
        "M commands' held its previous command for those steps."
    )
    return table


# ----------------------------------------------------------------- trends
Verdict = bool | str
"""A claim's outcome on our runs: True / False, or the reason it is unknown."""


def _rejection(run: RunInfo) -> str:
    return next((f for f in run.flags() if f.startswith("rejected")), "no tracking step")


def _judge(runs: list[RunInfo | None], test: Callable[[], Verdict]) -> str:
    """The ours-cell of one claim: ``–`` (a run missing), ``excluded: ...`` (a run mostly
    rejected by the backend: never a win), ``unknown (...)``, else ``yes``/``no`` with the
    incomplete runs named."""
    if any(r is None for r in runs):
        return "–"
    present = [r for r in runs if r is not None]
    bad = [r for r in present if r.mostly_rejected]
    if bad:
        return "excluded: " + "; ".join(f"{r.run_id} {_rejection(r)}" for r in bad)
    verdict = test()
    if isinstance(verdict, str):
        return f"unknown ({verdict})"
    caveats = [
        f"{r.run_id} stopped " + ("by a fault" if r.metrics.get("fault") else "at the cap")
        for r in present
        if not r.metrics.get("completed", True)
    ]
    return ("yes" if verdict else "no") + (f" ({'; '.join(caveats)})" if caveats else "")


def _keeps_bounds(run: RunInfo) -> Verdict:
    if "any_violation" not in run.metrics:
        return f"no any_violation in {run.run_id} metrics"
    return not bool(run.metrics["any_violation"])


def _violates(run: RunInfo) -> Verdict:
    keeps = _keeps_bounds(run)
    return keeps if isinstance(keeps, str) else not keeps


def _max_err(run: RunInfo) -> float | None:
    values = [v for v in (run.metrics.get("err_max_mm") or {}).values() if v is not None]
    return max(values) if values else None


def _less(a: RunInfo, b: RunInfo, value: Callable[[RunInfo], float | None], what: str) -> Verdict:
    """value(a) < value(b), or why it is unknown."""
    va, vb = value(a), value(b)
    missing = [r.run_id for r, v in ((a, va), (b, vb)) if v is None]
    if missing:
        return f"no {what} in {', '.join(missing)}"
    return float(va) < float(vb)


def _metric(key: str) -> Callable[[RunInfo], float | None]:
    return lambda run: run.metrics.get(key)


def _axes_less(a: RunInfo, b: RunInfo) -> Verdict:
    """Mean |e| of ``a`` below ``b``'s on every axis."""
    ea, eb = a.metrics.get("err_mean_mm") or {}, b.metrics.get("err_mean_mm") or {}
    if any(ea.get(x) is None or eb.get(x) is None for x in AXES):
        return f"no per-axis mean error in {a.run_id} or {b.run_id}"
    return all(float(ea[x]) < float(eb[x]) for x in AXES)


def _paper_violates(role: str, controller: str) -> bool:
    row = TABLE_II[(role, controller)]
    return any(v > PAPER_BOUNDS["velocity"] for v in row["vel_max"].values()) or any(
        v > PAPER_BOUNDS["torque"] for v in row["tau_max"].values()
    )


# the measured figures behind each claim (ours, paper), so that a claim that does not hold
# shows the numbers that decide it
def _mm(value: float | None) -> str:
    return "–" if value is None else f"{float(value):.2f}"


def _bound_figures(run: RunInfo | None) -> str | None:
    """Largest true |τ| and |θ̇| against their bounds, and the violated-step count."""
    if run is None:
        return None
    m = run.metrics
    tau, vel = m.get("tau_max"), m.get("vel_max")
    if not tau or not vel:
        return "no tau_max / vel_max"
    tb, vb = m.get("torque_bound") or [None], m.get("velocity_bound") or [None]
    text = (
        f"max ∣τ∣ {max(tau):.2f} of ±{max(tb):g} N·m, max ∣θ̇∣ {max(vel):.1f} of ±{max(vb):g} rad/s"
    )
    steps = m.get("violation_steps") or {}
    bad = {kind: int(n) for kind, n in steps.items() if n} if isinstance(steps, dict) else {}
    return text + "".join(f", {n} steps beyond the {kind} bound" for kind, n in bad.items())


def _paper_bound_figures(role: str, controller: str) -> str:
    row = TABLE_II[(role, controller)]
    return (
        f"max ∣τ∣ {max(row['tau_max'].values()):.2f} of ±{PAPER_BOUNDS['torque']:g}, "
        f"max ∣θ̇∣ {max(row['vel_max'].values()):.1f} of ±{PAPER_BOUNDS['velocity']:g}"
    )


def _pair(a: float | None, b: float | None, unit: str, ratio: bool = False, digits: int = 2) -> str:
    def fmt(v: float | None) -> str:
        return "–" if v is None else f"{float(v):.{digits}f}"

    text = f"{fmt(a)} vs {fmt(b)} {unit}"
    if ratio and a and b is not None:
        text += f" ({float(b) / float(a):.1f}×)"
    return text


def _axes(m: dict[str, Any], key: str) -> str:
    values = m.get(key) or {}
    return "/".join(_mm(values.get(x)) for x in AXES)


def _mean_figures(p: RunInfo | None, h: RunInfo | None) -> str | None:
    """MPC 1 vs Hi-MPC mean |e| per axis, with the model's own error and σ_P that explain
    it (the BNN's error where each posture went)."""
    if p is None or h is None:
        return None
    pm, hm = p.metrics, h.metrics
    return (
        f"∣e∣ {_axes(pm, 'err_mean_mm')} vs {_axes(hm, 'err_mean_mm')} mm; BNN error "
        f"{_axes(pm, 'model_err_mean_mm')} vs {_axes(hm, 'model_err_mean_mm')} mm; mean "
        f"‖σ_P‖ {_pair(pm.get('sigma_p_norm_mean_mm'), hm.get('sigma_p_norm_mean_mm'), 'mm')}"
    )


def trends_table(runs: list[RunInfo]) -> PairedTable | None:
    """The paper's qualitative claims checked on our runs (plain controllers only: a
    feedback variant never stands in for Hi-MPC). Paper cells are derived from the
    published values where there are numbers, and are ``n/a`` where the paper has no such
    experiment."""

    def get(role: str, key: str) -> RunInfo | None:
        picked = _pick(runs, role, key)
        return picked[-1] if picked else None

    def yn(value: bool) -> str:
        return "yes" if value else "no"

    rows: list[tuple[str, str, str, str, str | None, str | None]] = []
    for role in ("circle", "square"):
        p, h = get(role, "primary"), get(role, "himpc")
        name = ROLE_LABELS[role]
        rows.append(
            (
                f"{name}: Hi-MPC keeps every bound",
                "Table II(b)",
                _judge([h], lambda h=h: _keeps_bounds(h)),
                yn(not _paper_violates(role, "himpc")),
                _bound_figures(h),
                _paper_bound_figures(role, "himpc"),
            )
        )
        rows.append(
            (
                f"{name}: MPC 1 violates a bound",
                "Table II(b)",
                _judge([p], lambda p=p: _violates(p)),
                yn(_paper_violates(role, "primary")),
                _bound_figures(p),
                _paper_bound_figures(role, "primary"),
            )
        )
        paper_max = max(TABLE_II[(role, "himpc")]["err_max"].values()) < max(
            TABLE_II[(role, "primary")]["err_max"].values()
        )
        rows.append(
            (
                f"{name}: Hi-MPC max ∣e∣ < MPC 1 max ∣e∣",
                "Table II(a)",
                _judge([h, p], lambda h=h, p=p: _less(h, p, _max_err, "max error")),
                yn(paper_max),
                None if h is None or p is None else _pair(_max_err(h), _max_err(p), "mm"),
                _pair(
                    max(TABLE_II[(role, "himpc")]["err_max"].values()),
                    max(TABLE_II[(role, "primary")]["err_max"].values()),
                    "mm",
                ),
            )
        )
    p, h = get("circle", "primary"), get("circle", "himpc")
    paper_mean = all(
        TABLE_II[("circle", "primary")]["err_mean"][x]
        < TABLE_II[("circle", "himpc")]["err_mean"][x]
        for x in AXES
    )
    rows.append(
        (
            "Circle: MPC 1 mean ∣e∣ < Hi-MPC on every axis",
            "Table II(a), Sec. IV-A-2 text",
            _judge([p, h], lambda p=p, h=h: _axes_less(p, h)),
            yn(paper_mean),
            _mean_figures(p, h),
            "∣e∣ "
            + " vs ".join(
                "/".join(_mm(TABLE_II[("circle", c)]["err_mean"][x]) for x in AXES)
                for c in ("primary", "himpc")
            )
            + " mm",
        )
    )
    p10, h10 = get("circle10", "primary"), get("circle10", "himpc")
    rows.append(
        (
            "10 mm circle: Hi-MPC mean ‖σ_τ‖ < MPC 1",
            "Sec. IV-A-2 text",
            _judge(
                [h10, p10], lambda: _less(h10, p10, _metric("sigma_tau_norm_mean"), "mean ‖σ_τ‖")
            ),
            yn(FIG4_SIGMA_TAU_MEAN_NORM["himpc"] < FIG4_SIGMA_TAU_MEAN_NORM["primary"]),
            None
            if h10 is None or p10 is None
            else _pair(
                h10.metrics.get("sigma_tau_norm_mean"),
                p10.metrics.get("sigma_tau_norm_mean"),
                "N·m",
                ratio=True,
                digits=3,
            ),
            _pair(
                FIG4_SIGMA_TAU_MEAN_NORM["himpc"],
                FIG4_SIGMA_TAU_MEAN_NORM["primary"],
                "N·m",
                ratio=True,
            ),
        )
    )
    rows.append(
        (
            "10 mm circle: Hi-MPC mean ‖σ_P‖ < MPC 1",
            "Sec. IV-A-2 text, Fig. 4 (qualitative)",
            _judge(
                [h10, p10], lambda: _less(h10, p10, _metric("sigma_p_norm_mean_mm"), "mean ‖σ_P‖")
            ),
            yn(FIG4_SIGMA_P_LOWER_WITH_HIMPC),
            None
            if h10 is None or p10 is None
            else _pair(
                h10.metrics.get("sigma_p_norm_mean_mm"),
                p10.metrics.get("sigma_p_norm_mean_mm"),
                "mm",
                ratio=True,
            ),
            None,
        )
    )
    for role in ("circle", "square", "circle10"):
        pi, h = get(role, "pinv"), get(role, "himpc")
        if pi is None and h is None:
            continue
        rows.append(
            (
                f"{ROLE_LABELS[role]}: Hi-MPC mean ‖e‖ < pseudo-inverse",
                "Table V (real robot only)",
                _judge(
                    [h, pi],
                    lambda h=h, pi=pi: _less(h, pi, _metric("err_norm_mean_mm"), "mean error"),
                ),
                TABLE_V_NA,
                None
                if h is None or pi is None
                else _pair(
                    h.metrics.get("err_norm_mean_mm"), pi.metrics.get("err_norm_mean_mm"), "mm"
                ),
                None,
            )
        )
    table = PairedTable(
        "Trends: the paper's claims on our runs",
        ["Claim", "Paper source"],
        ["holds", "measured (Hi-MPC vs MPC 1 / pseudo-inverse)"],
        csv_names=["holds", "measured"],
        caveat="",
    )
    table.rows = [
        ([claim, source], [Value(ours, paper), Value(figures, paper_figures)])
        for claim, source, ours, paper, figures, paper_figures in rows
    ]
    table.note = (
        "Each cell: ours (paper). The paper's column is derived from its tables "
        "and text (Tables II, V; Sec. IV-A-2); 'n/a (real robot, Table V)': the "
        "paper compared Hi-MPC with the pseudo-inverse only on its real robot, "
        "never in simulation. Ours: '–' a run is missing; 'unknown (...)' the runs "
        "lack the metric; 'excluded: ...' a run had more than half of its "
        "tracking commands rejected by the backend, so it is no result (never "
        "counted as a win); runs stopped at the safety cap are named. Plain "
        "controllers only (feedback variants are in Tables II and V). 'measured': "
        "the figures that decide each claim, Hi-MPC first, then MPC 1 (or the "
        "pseudo-inverse); for 'MPC 1 mean ∣e∣' MPC 1 first, with each run's mean "
        "BNN error (P̃ − true tip) and ‖σ_P‖ along its postures."
    )
    return table


# ----------------------------------------------------------------- weights
def _weight_diff(weights: dict[str, Any]) -> list[str]:
    """The weight names whose values are not the paper's circle values (each entry)."""
    differ = []
    for name, paper in CIRCLE_WEIGHTS.items():
        value = weights.get(name)
        values = value if isinstance(value, list | tuple) else [value]
        if value is None or any(
            v is None or abs(float(v) - paper) > 1e-9 * abs(paper) for v in values
        ):
            differ.append(name)
    return differ


def weights_notes(runs: list[RunInfo]) -> list[str]:
    """Report lines on the MPC weights each MPC run used, against the paper's: the paper
    tuned them per test and published only the circle's."""
    same, own, unknown = [], [], []
    for run in runs:
        if run.controller not in ("primary", "himpc"):
            continue
        ctrl = run.config.get("controller") or {}
        mpcs = ("primary", "secondary") if run.controller == "himpc" else ("primary",)
        if any(not isinstance((ctrl.get(m) or {}).get("weights"), dict) for m in mpcs):
            unknown.append(run)
            continue
        diff = sorted({d for m in mpcs for d in _weight_diff(ctrl[m]["weights"])})
        (own if diff else same).append((run, diff))
    paper = ", ".join(f"W_{k} = {v:g}" for k, v in CIRCLE_WEIGHTS.items())
    lines = [
        f"The paper tuned the MPC weights by hand for each test, the same for MPC 1 and "
        f"Hi-MPC, and published only the circle's ({paper}; each a multiple of the "
        "identity); for the square and the 10 mm circle it says only that they are "
        '"in the same order of magnitude".'
    ]
    borrowed = [r for r, _ in same if r.role in ("square", "circle10")]
    if borrowed:
        lines.append(
            "These square and 10 mm circle runs use the circle's published weights, "
            "not the paper's (unpublished) per-test ones: "
            + ", ".join(f"{r.run_id} ({ROLE_LABELS[r.role]}, {r.label})" for r in borrowed)
            + ". Per-path weights: the experiment's `path_overrides` / "
            "`controller_overrides` (conf/experiment/paper.yaml)."
        )
    if own:
        lines.append(
            "Runs with their own weights (differing from the circle's in): "
            + ", ".join(
                f"{r.run_id} ({ROLE_LABELS[r.role]}, {r.label}: {', '.join(d)})" for r, d in own
            )
            + "."
        )
    if unknown:
        lines.append(
            "Runs whose config records no MPC weights: "
            + ", ".join(r.run_id for r in unknown)
            + "."
        )
    return lines if len(lines) > 1 else []
