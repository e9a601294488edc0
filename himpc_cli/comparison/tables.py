"""The comparison tables, ours beside the paper's, built from run and evaluation artifacts.

Each table is a ``PairedTable``: rows of label cells and value cells, every value cell a
pair (ours, paper). Markdown, LaTeX and the terminal show ``ours (paper)`` in one cell;
the CSV has one column for ours and one (``*_paper``) for the paper's value. A ``*``
marks a value beyond its bound. The paper's values come from
``himpc_cli/report/paper_reference.py``; the paper's simulation is the authors' V-REP
model, so the comparison is of trends (who wins, which bounds hold, ratios).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from himpc_cli.comparison.gather import ROLE_LABELS, RunInfo
from himpc_cli.report.paper_reference import (
    FIG4_SIGMA_TAU_MEAN_NORM,
    TABLE_I,
    TABLE_II,
    TABLE_V,
)
from himpc_cli.report.tables import Table

AXES = ("x", "y", "z")
CONTROL_LABELS = {"himpc": "Hi-MPC", "primary": "MPC 1", "pinv": "Pseudo-inverse"}
MOTOR_LABELS = {"roll": "Roll", "elbow1": "Elbow 1", "elbow2": "Elbow 2", "pitch": "Pitch",
                "yaw": "Yaw"}
PAPER_BOUNDS = {"velocity": 100.0, "torque": 10.0}
PAPER_PATHS = {"circle": (0.015, 60.0), "square": (0.020, 75.0), "circle10": (0.010, None)}
TREND_NOTE = ("Each cell: ours (paper). The paper's numbers are from the authors' V-REP "
              "simulation (Table V: their real robot), not this DART model: compare trends "
              "(who wins, which bounds hold, ratios), not identical numbers.")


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
    note: str = TREND_NOTE
    csv_names: list[str] | None = None
    """Machine-friendly names of the value columns in the CSV (default ``values``)."""

    def _fmt(self, value: float | str | None, mark: bool) -> str:
        if value is None:
            return "–"
        text = f"{value:.{self.digits}f}" if isinstance(value, float | int) else str(value)
        return text + ("*" if mark else "")

    def display(self) -> Table:
        table = Table(self.title, [*self.labels, *self.values], note=self.note)
        for labels, values in self.rows:
            cells: list[str | float | None] = list(labels)
            for v in values:
                ours = self._fmt(v.ours, v.ours_mark)
                cells.append(ours if v.paper is None else
                             f"{ours} ({self._fmt(v.paper, v.paper_mark)})")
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
                cells += [" ".join(n for n, v in zip(names, values, strict=True) if v.ours_mark),
                          " ".join(n for n, v in zip(names, values, strict=True)
                                   if v.paper_mark)]
            table.rows.append(cells)
        return table

    def files(self, stem: str) -> dict[str, bytes]:
        shown = self.display()
        return {f"{stem}.csv": self.csv_table().to_csv().encode(),
                f"{stem}.md": shown.to_markdown().encode(),
                f"{stem}.tex": shown.to_latex().encode()}


def _f(value: Any) -> float | None:
    return None if value is None else float(value)


def _path_note(runs: list[RunInfo]) -> str:
    differing = []
    for run in runs:
        size, duration = PAPER_PATHS.get(run.role, (None, None))
        p = run.path
        if (size is not None and abs(float(p.get("size", 0)) - size) > 1e-9) or (
                duration is not None and abs(float(p.get("duration", 0)) - duration) > 1e-9):
            differing.append(f"{run.run_id} ({run.path_label()})")
    if not differing:
        return ""
    return (" Paths differing from the paper's (size or T), so their paper values are "
            "those of the paper's path: " + "; ".join(differing) + ".")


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
        table = PairedTable(f"Table I({letter}): RMSE ({unit}) of the BNN {what} (model "
                            f"{model_id})", [""], labels, digits=3,
                            csv_names=[f"rmse_{label.lower().replace(' ', '')}"
                                       for label in labels])
        paper = TABLE_I.get(name, {})
        for split, key in (("Train set", "rmse_train"), ("Test set", "rmse_test"),
                           ("All data", "rmse_all")):
            ours = group.get(key)
            if ours is None:
                continue
            ref = paper.get(split, {})
            table.rows.append(([split], [Value(float(v), _f(ref.get(label)))
                                         for v, label in zip(ours, labels, strict=True)]))
        out.append((f"table_I_{name}", table))
    return out


# ----------------------------------------------------------------- Table II
def _pick(runs: list[RunInfo], role: str, controller: str) -> list[RunInfo]:
    return [r for r in runs if r.role == role and r.controller == controller]


def _motor_labels(run: RunInfo) -> list[str]:
    return [MOTOR_LABELS.get(m, m) for m in run.metrics.get("motors", [])]


def table_ii(runs: list[RunInfo]) -> tuple[PairedTable, PairedTable] | None:
    """Table II(a) and II(b): MPC 1 vs Hi-MPC on the circle and the square."""
    chosen = [(role, r) for role in ("circle", "square") for c in ("primary", "himpc")
              for r in _pick(runs, role, c)]
    if not chosen:
        return None
    a = PairedTable("Table II(a): execution time, scaling and tip errors (mm)",
                    ["Shape", "Control", "Run"],
                    ["T (s)", "T_act (s)", "s̄", "∣ε̄_P∣ x", "y", "z", "∣ε_P∣max x", "y", "z"],
                    csv_names=["T_s", "T_act_s", "s_mean", *[f"err_mean_{a}_mm" for a in AXES],
                               *[f"err_max_{a}_mm" for a in AXES]])
    motors = _motor_labels(chosen[0][1])
    b = PairedTable("Table II(b): max |θ̇| (rad/s) and max |τ| (N·m) per motor; * beyond "
                    "the bound", ["Shape", "Control", "Run"],
                    ["θ̇ bound", *motors, "τ bound", *motors],
                    csv_names=["vel_bound", *[f"vel_max_{m}" for m in motors], "tau_bound",
                               *[f"tau_max_{m}" for m in motors]])
    for role, run in chosen:
        m = run.metrics
        paper = TABLE_II.get((role, run.controller), {})
        labels = [ROLE_LABELS[role], CONTROL_LABELS[run.controller], run.run_id]
        pm, px = paper.get("err_mean", {}), paper.get("err_max", {})
        a.rows.append((labels, [
            Value(_f(m.get("T")), _f(paper.get("T"))),
            Value(_f(m.get("T_act")) if m.get("T_act") is not None else "stopped",
                  _f(paper.get("T_act"))),
            Value(_f(m.get("s_mean")), _f(paper.get("s_mean"))),
            *[Value(_f(m["err_mean_mm"].get(x)), _f(pm.get(x))) for x in AXES],
            *[Value(_f(m["err_max_mm"].get(x)), _f(px.get(x))) for x in AXES]]))
        vb, tb = m["velocity_bound"], m["torque_bound"]
        pv, pt = paper.get("vel_max", {}), paper.get("tau_max", {})
        vel = [Value(float(v), _f(pv.get(label)), v > bound,
                     (pv.get(label) or 0.0) > PAPER_BOUNDS["velocity"])
               for v, bound, label in zip(m["vel_max"], vb, motors, strict=True)]
        tau = [Value(float(v), _f(pt.get(label)), v > bound,
                     (pt.get(label) or 0.0) > PAPER_BOUNDS["torque"])
               for v, bound, label in zip(m["tau_max"], tb, motors, strict=True)]
        b.rows.append((labels, [
            Value(f"±{max(vb):g}", f"±{PAPER_BOUNDS['velocity']:g}" if paper else None),
            *vel,
            Value(f"±{max(tb):g}", f"±{PAPER_BOUNDS['torque']:g}" if paper else None),
            *tau]))
    note = _path_note([r for _, r in chosen])
    a.note += " Errors over the error window (initial positioning excluded)." + note
    b.note += (" Measured velocities and noiseless motor torques over every tracking step "
               "(initial positioning included)." + note)
    return a, b


# ----------------------------------------------------------------- Fig. 4
def fig4_table(runs: list[RunInfo]) -> PairedTable | None:
    """Mean σ_P and mean ‖σ_τ‖, MPC 1 vs Hi-MPC on the 10 mm circle from home."""
    chosen = [r for c in ("primary", "himpc") for r in _pick(runs, "circle10", c)]
    if not chosen:
        return None
    table = PairedTable("Fig. 4 comparison: BNN uncertainty along the 10 mm circle",
                        ["Control", "Run"],
                        ["mean σ_P x (mm)", "y", "z", "mean ‖σ_P‖ (mm)", "mean ‖σ_τ‖ (N·m)",
                         "mean ‖e‖ (mm)"], digits=3,
                        csv_names=["sigma_p_mean_x_mm", "sigma_p_mean_y_mm",
                                   "sigma_p_mean_z_mm", "sigma_p_norm_mean_mm",
                                   "sigma_tau_norm_mean_Nm", "err_norm_mean_mm"])
    for run in chosen:
        m = run.metrics
        sp = m.get("sigma_p_mean_mm", {})
        table.rows.append(([CONTROL_LABELS[run.controller], run.run_id], [
            *[Value(_f(sp.get(x))) for x in AXES], Value(_f(m.get("sigma_p_norm_mean_mm"))),
            Value(_f(m.get("sigma_tau_norm_mean")),
                  _f(FIG4_SIGMA_TAU_MEAN_NORM.get(run.controller))),
            Value(_f(m.get("err_norm_mean_mm")))]))
    prim, him = _pick(chosen, "circle10", "primary"), _pick(chosen, "circle10", "himpc")
    if prim and him:
        def ratio(key: str) -> float | None:
            a, b = prim[-1].metrics.get(key), him[-1].metrics.get(key)
            return None if a is None or not b else float(a) / float(b)

        paper_ratio = FIG4_SIGMA_TAU_MEAN_NORM["primary"] / FIG4_SIGMA_TAU_MEAN_NORM["himpc"]
        table.rows.append((["ratio MPC 1 / Hi-MPC", ""], [
            Value(None), Value(None), Value(None), Value(ratio("sigma_p_norm_mean_mm")),
            Value(ratio("sigma_tau_norm_mean"), paper_ratio), Value(ratio("err_norm_mean_mm"))]))
    table.note += (" Paper: only the mean ‖σ_τ‖ is published (Sec. IV-A-2 text). Means over "
                   "every tracking step." + _path_note(chosen))
    return table


# ----------------------------------------------------------------- Table V
def table_v(runs: list[RunInfo]) -> PairedTable | None:
    """Hi-MPC vs the pseudo-inverse controller: mean and max |e| per axis."""
    chosen = [(role, r) for role in ("circle", "square", "circle10")
              for c in ("pinv", "himpc") for r in _pick(runs, role, c)]
    if not chosen:
        return None
    table = PairedTable("Table V: tip errors (mm), Hi-MPC vs the classical pseudo-inverse "
                        "controller, initial positioning excluded", ["Path", "Control", "Run"],
                        ["∣ε̄_P∣ x", "y", "z", "∣ε_P∣max x", "y", "z"],
                        csv_names=[*[f"err_mean_{a}_mm" for a in AXES],
                                   *[f"err_max_{a}_mm" for a in AXES]])
    for role, run in chosen:
        m = run.metrics
        paper = TABLE_V.get(run.controller, {})
        label = "Classical" if run.controller == "pinv" else CONTROL_LABELS[run.controller]
        table.rows.append(([ROLE_LABELS[role], label, run.run_id], [
            *[Value(_f(m["err_mean_mm"].get(x)), _f(paper.get("err_mean", {}).get(x)))
              for x in AXES],
            *[Value(_f(m["err_max_mm"].get(x)), _f(paper.get("err_max", {}).get(x)))
              for x in AXES]]))
    table.note += (" The paper's Table V is from the real robot (path not named per row); its "
                   "values stand beside every path here. Errors over each run's error window.")
    return table


# ----------------------------------------------------------------- trends
def trends_table(runs: list[RunInfo]) -> PairedTable | None:
    """The paper's qualitative claims, checked on our runs (yes / no / – when missing)."""
    def get(role: str, controller: str) -> RunInfo | None:
        picked = _pick(runs, role, controller)
        return picked[-1] if picked else None

    def yn(value: bool | None) -> str:
        return "–" if value is None else ("yes" if value else "no")

    def mean_err(run: RunInfo | None) -> float | None:
        return None if run is None else run.metrics.get("err_norm_mean_mm")

    def max_err(run: RunInfo | None) -> float | None:
        if run is None:
            return None
        values = [v for v in run.metrics["err_max_mm"].values() if v is not None]
        return max(values) if values else None

    rows: list[tuple[str, bool | None, bool]] = []
    for role in ("circle", "square"):
        p, h = get(role, "primary"), get(role, "himpc")
        rows.append((f"{ROLE_LABELS[role]}: Hi-MPC keeps every bound",
                     None if h is None else not h.metrics.get("any_violation", False), True))
        rows.append((f"{ROLE_LABELS[role]}: MPC 1 violates a bound",
                     None if p is None else bool(p.metrics.get("any_violation", False)), True))
        mp, mh = max_err(p), max_err(h)
        paper_max = (max(TABLE_II[(role, "himpc")]["err_max"].values())
                     < max(TABLE_II[(role, "primary")]["err_max"].values()))
        rows.append((f"{ROLE_LABELS[role]}: Hi-MPC max ∣e∣ < MPC 1 max ∣e∣",
                     None if mp is None or mh is None else mh < mp, paper_max))
    p10, h10 = get("circle10", "primary"), get("circle10", "himpc")
    rows.append(("10 mm circle: Hi-MPC mean ‖σ_τ‖ < MPC 1",
                 None if p10 is None or h10 is None else
                 h10.metrics["sigma_tau_norm_mean"] < p10.metrics["sigma_tau_norm_mean"], True))
    rows.append(("10 mm circle: Hi-MPC mean ‖σ_P‖ < MPC 1",
                 None if p10 is None or h10 is None else
                 h10.metrics["sigma_p_norm_mean_mm"] < p10.metrics["sigma_p_norm_mean_mm"], True))
    for role in ("circle", "square", "circle10"):
        pi, h = get(role, "pinv"), get(role, "himpc")
        if pi is None and h is None:
            continue
        ep, eh = mean_err(pi), mean_err(h)
        rows.append((f"{ROLE_LABELS[role]}: Hi-MPC mean ‖e‖ < pseudo-inverse",
                     None if ep is None or eh is None else eh < ep, True))
    table = PairedTable("Trends: the paper's claims on our runs", ["Claim"], ["holds"])
    table.rows = [([claim], [Value(yn(ours), yn(paper))]) for claim, ours, paper in rows]
    table.note = ("Each cell: ours (paper). The paper's column is read from its tables and "
                  "text (Tables II, V; Sec. IV-A-2).")
    return table
