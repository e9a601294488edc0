"""Table II metrics of a tracking run, and the tables written and printed from them.

Definitions (SI in the record, mm / ms in the metrics where named):

* **Steps**: only the tracking phase counts; the approach of ``on_path`` paths never does.
* **Start residual** (``on_path`` paths): |P̃(θ_start) − P_d(0)| of the start posture [mm].
* **Error window**: tip errors e = P_true − P_d(τ) (noiseless tip, reference at the
  step's advanced path time). For paths started on the path, every tracking step. For
  paths started from home, the initial positioning is excluded (as the paper does for
  Tables II and V): the window starts at the first step where ‖e‖ ≤ ``settle_tolerance``
  or where the control time t ≥ ``settle_time``, whichever comes first.
* **T_act**: control time at which the path time reached T (None if the safety cap
  stopped the run); **s̄**: mean applied scaling over every tracking step.
* **Bounds**: max |θ̇| (measured) and max |τ| (noiseless motor torque) per motor over
  every tracking step, INCLUDING the initial positioning; a violation is a value beyond
  the bound (``violations``); max |θ| is checked against the position bounds likewise.
* **Uncertainty** (the Fig. 4 comparison), over every tracking step: mean σ_P per axis
  and mean ‖σ_P‖ [mm] of the kinematic BNN at the measured θ, mean ‖σ_τ‖ [N·m] of the
  dynamic BNN at the measured (θ, θ̇).
* **Solver status** (``solver_status``), per MPC the controller runs (Hi-MPC: primary and
  secondary; MPC 1: primary; the pseudo-inverse runs none), the tracking steps counted
  under each ``SolveStatus`` value (``control/status.py``: ``converged``, ``max_iter``
  with the max and median constraint violation of those steps when the record has
  ``<mpc>_violation``, ``line_search_exhausted``, ``trust_region_collapsed``,
  ``qp_failed``, ``non_finite``, ``solver_failed``, ``raised``, ``skipped``) and
  ``other`` (a text that is no status, listed in ``other_statuses``: never silently
  dropped); ``failed`` is the sum of the failure classes (``SolveStatus.failed``), whose
  texts (status and detail) are kept with counts in ``failure_messages``. A record
  written before the enum (one combined text per step) is classified by
  ``parse_status``.
* **Plan sources**: the applied plan's ``source`` counts (``secondary``, ``primary``,
  ``shifted_plan``, ``hold``, ``pinv``; an unknown source is counted under its own name
  and listed in ``unknown_sources``); fallbacks = tracking steps not driven by the
  controller's nominal source (Hi-MPC: the secondary; MPC 1: the primary;
  pseudo-inverse: pinv); ``clamped`` commands (changed by the command filter); commands
  rejected by the backend (``rejected_commands``: approach and tracking;
  ``rejected_track_commands``: tracking steps only, out of ``n_steps``).
* **Solve times**: median / p95 / max per MPC and of the whole control step [ms].
"""

from __future__ import annotations

import re
from collections import Counter
from typing import Any

import numpy as np

from himpc_cli.control.models import Bounds
from himpc_cli.control.status import FAILED, SolveStatus, parse_status, status_text
from himpc_cli.report.paper_reference import TABLE_II
from himpc_cli.report.tables import Table
from himpc_cli.tracking.config import TrackSettings
from himpc_cli.tracking.loop import RunRecord

MM = 1e3
AXES = ("x", "y", "z")
FIRST_CHOICE = {"himpc": "secondary", "primary": "primary", "pinv": "pinv"}
"""The nominal plan source of each controller kind (any other source is a fallback)."""
KNOWN_SOURCES = ("secondary", "primary", "shifted_plan", "hold", "pinv")
MPCS_OF = {"himpc": ("primary", "secondary"), "primary": ("primary",), "pinv": ()}
"""The MPCs whose solver status each controller kind records."""
STATUS_CLASSES = (*(s.value for s in SolveStatus), "other")
"""The keys a ``solver_status`` entry counts steps under (``failed`` sums ``FAILED``)."""
CONTROL_LABELS = {"himpc": "Hi-MPC", "primary": "MPC 1", "pinv": "Pseudo-inverse"}
MOTOR_LABELS = {
    "roll": "Roll",
    "elbow1": "Elbow 1",
    "elbow2": "Elbow 2",
    "pitch": "Pitch",
    "yaw": "Yaw",
}


def error_window(t: np.ndarray, err_norm: np.ndarray, start: str, settings: TrackSettings) -> int:
    """Index of the first tracking step the error metrics count (see module docstring)."""
    if start != "home" or len(t) == 0:
        return 0
    hits = np.flatnonzero(
        (err_norm <= settings.settle_tolerance) | (t >= settings.settle_time - 1e-9)
    )
    return int(hits[0]) if hits.size else len(t)


def _time_stats(values: np.ndarray) -> dict[str, float | None]:
    v = values[np.isfinite(values)] * 1e3
    if v.size == 0:
        return {"median_ms": None, "p95_ms": None, "max_ms": None, "n": 0}
    return {
        "median_ms": float(np.median(v)),
        "p95_ms": float(np.percentile(v, 95)),
        "max_ms": float(v.max()),
        "n": int(v.size),
    }


def _per_axis(values: np.ndarray) -> dict[str, float | None]:
    if values.size == 0:
        return dict.fromkeys(AXES)
    return {a: float(x) if np.isfinite(x) else None for a, x in zip(AXES, values, strict=True)}


def status_class(status: str) -> str:
    """The ``STATUS_CLASSES`` key of one recorded status (a ``SolveStatus`` value, or an
    older combined text; ``other`` for anything else)."""
    member, _ = parse_status(status)
    return "other" if member is None else member.value


def _finite_stats(values: list[float]) -> dict[str, float | int | None]:
    v = np.asarray([x for x in values if x is not None and np.isfinite(x)], float)
    if v.size == 0:
        return {"max": None, "median": None, "n": 0}
    return {"max": float(v.max()), "median": float(np.median(v)), "n": int(v.size)}


def count_statuses(
    statuses: list[str],
    violations: list[float] | None = None,
    details: list[str] | None = None,
) -> dict[str, Any]:
    """Counts of ``statuses`` (one per step) by ``status_class``, ``failed`` (their sum
    over ``FAILED``), the distinct failure texts (``<status>: <detail>``; ``details``
    one per step, None: the detail is the older combined text's) and unknown texts
    with their counts, and the max / median of ``violations`` (one per step, NaN where
    unknown; None: no violation field) over the ``max_iter`` steps."""
    parsed = [parse_status(s) for s in statuses]
    if details is not None:
        parsed = [(m, d or old) for (m, old), d in zip(parsed, details, strict=True)]
    classes = ["other" if m is None else m.value for m, _ in parsed]
    out: dict[str, Any] = {"steps": len(statuses)}
    out.update({c: classes.count(c) for c in STATUS_CLASSES})
    out["failed"] = sum(out[s.value] for s in FAILED)
    out["failure_messages"] = dict(
        sorted(Counter(status_text(m, d) for m, d in parsed if m in FAILED).items())
    )
    out["other_statuses"] = dict(
        sorted(
            Counter(str(s) for s, c in zip(statuses, classes, strict=True) if c == "other").items()
        )
    )
    if violations is None:
        out["max_iter_violation"] = None
    else:
        out["max_iter_violation"] = _finite_stats(
            [float(v) for v, c in zip(violations, classes, strict=True) if c == "max_iter"]
        )
    return out


def _field(record: RunRecord, key: str, default: Any) -> list[Any]:
    """``key`` of every tracking step, ``default`` where a step record lacks it."""
    return [s.get(key, default) for s in record.steps if s["phase"] == "track"]


def solver_accounting(record: RunRecord, kind: str) -> dict[str, Any]:
    """Solver status classes per MPC, plan sources, fallbacks, clamped and rejected
    commands of the tracking steps (see module docstring)."""
    status: dict[str, Any] = {}
    for mpc in MPCS_OF.get(kind, ("primary", "secondary")):
        has_violation = any(f"{mpc}_violation" in s for s in record.steps if s["phase"] == "track")
        violations = (
            [
                float("nan") if v is None else float(v)
                for v in _field(record, f"{mpc}_violation", None)
            ]
            if has_violation
            else None
        )
        status[mpc] = count_statuses(
            [str(s) for s in _field(record, f"{mpc}_status", "")],
            violations,
            [str(d) for d in _field(record, f"{mpc}_detail", "")],
        )
    sources = Counter(str(s) for s in _field(record, "source", "?"))
    nominal = FIRST_CHOICE.get(kind)
    rejected_all = [bool(s.get("rejected", False)) for s in record.steps]
    return {
        "solver_status": status,
        "failures": {
            mpc: int(status[mpc]["failed"]) if mpc in status else 0
            for mpc in ("primary", "secondary")
        },
        "sources": dict(sorted(sources.items())),
        "unknown_sources": sorted(s for s in sources if s not in KNOWN_SOURCES),
        "nominal_source": nominal,
        "fallbacks": int(sum(n for s, n in sources.items() if s != nominal)),
        "clamped": int(sum(bool(c) for c in _field(record, "clamped", False))),
        "rejected_commands": int(sum(rejected_all)),
        "rejected_track_commands": int(sum(bool(r) for r in _field(record, "rejected", False))),
    }


def compute_metrics(
    record: RunRecord,
    bounds: Bounds,
    kind: str,
    start: str,
    settings: TrackSettings,
    motor_names: list[str],
) -> dict[str, Any]:
    """Every number of the run (JSON-able; see module docstring). A run stopped by a
    fault may have no tracking step (maxima 0, means None) and non-finite model outputs
    at some steps (the σ and model-error means skip them)."""
    n = len(motor_names)

    def col(key: str, width: int) -> np.ndarray:
        return record.column(key).reshape(-1, width)

    t = record.column("t")
    err = col("tip_true", 3) - col("reference", 3)
    norm = np.linalg.norm(err, axis=1) if err.size else np.zeros(0)
    first = error_window(t, norm, start, settings)
    window = np.abs(err[first:]) * MM
    in_window = window.size > 0
    theta_dot = np.abs(col("theta_dot", n))
    tau = np.abs(col("tau_true", n))
    theta = np.abs(col("theta", n))
    vel_max, tau_max, pos_max = (
        a.max(0) if len(a) else np.zeros(n) for a in (theta_dot, tau, theta)
    )
    sigma_p = col("pred_sigma", 3) * MM
    model_err = np.abs(col("tip_true", 3) - col("pred_tip", 3)) * MM
    sigma_tau_norm = np.linalg.norm(col("sigma_tau", n), axis=1)
    path_time = record.column("path_time")
    violated = {
        "velocity": vel_max > bounds.velocity,
        "torque": tau_max > bounds.torque,
        "position": pos_max > bounds.position,
    }
    beyond = {
        "velocity": theta_dot > bounds.velocity,
        "torque": tau > bounds.torque,
        "position": theta > bounds.position,
    }
    return {
        **solver_accounting(record, kind),
        "controller": kind,
        "completed": record.completed,
        "stop_reason": record.stop_reason,
        "T": record.duration,
        "T_act": record.t_act,
        "dt": record.dt,
        "path_time_end": float(path_time[-1]) if len(path_time) else 0.0,
        "n_steps": len(t),
        "n_approach_steps": len(record.column("t", "approach")),
        "start_residual_mm": None if record.start_residual is None else record.start_residual * MM,
        "error_window": {
            "first_step": first,
            "start_time": float(t[first]) if first < len(t) else None,
            "n_steps": len(t) - first,
            "rule": "all tracking steps"
            if start != "home"
            else f"from |e| <= {settings.settle_tolerance * MM:g} mm or t >= "
            f"{settings.settle_time:g} s",
        },
        "s_mean": float(record.column("s").mean()) if len(t) else None,
        "err_mean_mm": _per_axis(window.mean(0) if in_window else np.zeros(0)),
        "err_max_mm": _per_axis(window.max(0) if in_window else np.zeros(0)),
        "err_norm_mean_mm": float(norm[first:].mean() * MM) if in_window else None,
        "err_norm_max_mm": float(norm[first:].max() * MM) if in_window else None,
        "err_norm_mean_all_mm": float(norm.mean() * MM) if len(norm) else None,
        "model_err_mean_mm": _per_axis(_finite_mean(model_err) if len(t) else np.zeros(0)),
        "motors": motor_names,
        "velocity_bound": bounds.velocity.tolist(),
        "torque_bound": bounds.torque.tolist(),
        "position_bound": bounds.position.tolist(),
        "vel_max": vel_max.tolist(),
        "tau_max": tau_max.tolist(),
        "theta_max": pos_max.tolist(),
        "cmd_vel_max": (np.abs(col("theta_dot_cmd", n)).max(0) if len(t) else np.zeros(n)).tolist(),
        "violations": {k: v.tolist() for k, v in violated.items()},
        "n_violations": int(sum(int(v.sum()) for v in violated.values())),
        "violation_steps": {
            k: int(np.any(v, axis=1).sum()) if v.size else 0 for k, v in beyond.items()
        },
        "any_violation": bool(any(np.any(v) for v in violated.values())),
        "sigma_p_mean_mm": _per_axis(_finite_mean(sigma_p) if len(t) else np.zeros(0)),
        "sigma_p_norm_mean_mm": _finite_scalar_mean(np.linalg.norm(sigma_p, axis=1)),
        "sigma_tau_norm_mean": _finite_scalar_mean(sigma_tau_norm),
        "solve_time": {
            "primary": _time_stats(record.column("primary_time")),
            "secondary": _time_stats(record.column("secondary_time")),
            "step": _time_stats(record.column("step_time")),
        },
        "wall_time_s": record.wall_time,
    }


def _finite_mean(values: np.ndarray) -> np.ndarray:
    """Column means of (M, k) ``values`` over the rows that are finite (NaN if none)."""
    rows = values[np.all(np.isfinite(values), axis=1)]
    return rows.mean(0) if len(rows) else np.full(values.shape[1], np.nan)


def _finite_scalar_mean(values: np.ndarray) -> float | None:
    """Mean of the finite entries of ``values`` (None if none)."""
    finite = values[np.isfinite(values)]
    return float(finite.mean()) if finite.size else None


def _mark(value: float, bound: float) -> str:
    return f"{value:.2f}*" if value > bound else f"{value:.2f}"


PAPER_PATHS = {"circle": (0.015, 60.0), "square": (0.020, 75.0)}
"""Size [m] and T [s] of the paper's Table II paths, by shape."""


def paper_row(
    shape: str, size: float, duration: float, kind: str, n_motors: int = 5
) -> dict[str, Any] | None:
    """The paper's Table II row for this path and controller, if the path is the paper's
    and the robot is its 5-motor simulation (a 4-motor real-robot run has none)."""
    ref = PAPER_PATHS.get(shape)
    if ref is None or n_motors != 5 or abs(size - ref[0]) > 1e-9 or abs(duration - ref[1]) > 1e-9:
        return None
    return TABLE_II.get((shape, kind))


def table_ii(
    m: dict[str, Any], shape: str, paper: dict[str, Any] | None = None
) -> tuple[Table, Table, Table]:
    """(Table II(a), Table II(b), the single wide CSV table) for the run, with the
    paper's row (``paper_row``) for comparison when given."""
    label = CONTROL_LABELS[m["controller"]]
    motors = [MOTOR_LABELS.get(n, n) for n in m["motors"]]
    a = Table(
        "Table II(a): execution time, scaling and tip errors (true tip, mm)",
        [
            "Shape",
            "Control",
            "T (s)",
            "T_act (s)",
            "s̄",
            "|ε̄_P| x",
            "y",
            "z",
            "|ε_P|max x",
            "y",
            "z",
        ],
        digits=2,
        note=f"Errors over {m['error_window']['rule']}; T_act '–': stopped at the safety cap.",
    )
    b = Table(
        "Table II(b): max |θ̇| (rad/s) and max |τ| (N·m) per motor; * beyond the bound",
        ["Shape", "Control", "θ̇ bound", *motors, "τ bound", *motors],
        digits=2,
        note="Measured velocities and noiseless motor torques over every tracking step.",
    )
    a.rows.append(
        [
            shape.capitalize(),
            label,
            m["T"],
            m["T_act"],
            m["s_mean"],
            *m["err_mean_mm"].values(),
            *m["err_max_mm"].values(),
        ]
    )
    vb, tb = m["velocity_bound"], m["torque_bound"]
    b.rows.append(
        [
            shape.capitalize(),
            label,
            f"±{max(vb):g}",
            *[_mark(v, bound) for v, bound in zip(m["vel_max"], vb, strict=True)],
            f"±{max(tb):g}",
            *[_mark(v, bound) for v, bound in zip(m["tau_max"], tb, strict=True)],
        ]
    )
    wide = Table(
        "Table II (one row per run)",
        [
            "shape",
            "control",
            "T_s",
            "T_act_s",
            "s_mean",
            *[f"err_mean_{x}_mm" for x in AXES],
            *[f"err_max_{x}_mm" for x in AXES],
            "vel_bound",
            *[f"vel_max_{n}" for n in m["motors"]],
            "tau_bound",
            *[f"tau_max_{n}" for n in m["motors"]],
            "any_violation",
        ],
        digits=4,
    )
    wide.rows.append(
        [
            shape,
            m["controller"],
            m["T"],
            m["T_act"],
            m["s_mean"],
            *m["err_mean_mm"].values(),
            *m["err_max_mm"].values(),
            max(vb),
            *m["vel_max"],
            max(tb),
            *m["tau_max"],
            str(m["any_violation"]),
        ]
    )
    if paper is not None:
        a.rows.append(
            [
                f"{shape.capitalize()} (paper)",
                label,
                paper["T"],
                paper["T_act"],
                paper["s_mean"],
                *paper["err_mean"].values(),
                *paper["err_max"].values(),
            ]
        )
        b.rows.append(
            [
                f"{shape.capitalize()} (paper)",
                label,
                "±100",
                *[_mark(v, 100.0) for v in paper["vel_max"].values()],
                "±10",
                *[_mark(v, 10.0) for v in paper["tau_max"].values()],
            ]
        )
    return a, b, wide


def _vs_bound(values: list[float], bounds: list[float]) -> str:
    return ", ".join(f"{_mark(v, b)}/{b:g}" for v, b in zip(values, bounds, strict=True))


_DECIMAL = re.compile(r"[-+]?(?:\d+\.\d*|\.\d+|\d+)(?:[eE][-+]?\d+)|[-+]?\d+\.\d*|\.\d+")


def group_messages(counts: dict[str, int]) -> dict[str, int]:
    """``counts`` of status texts with their decimal numbers (e.g. a violation 0.0123)
    shown as ``…``, summed per resulting text (for display; the metrics keep every text
    as the solver wrote it). Integers (e.g. iteration counts) are kept."""
    out: Counter[str] = Counter()
    for text, n in counts.items():
        out[_DECIMAL.sub("…", text)] += int(n)
    return dict(sorted(out.items()))


def _short(counts: dict[str, int]) -> str:
    return "; ".join(f"{n}× {text}" for text, n in group_messages(counts).items())


def status_rows(m: dict[str, Any]) -> list[list[str]]:
    """Summary rows of the solver-status accounting (one per MPC, plus the failure and
    unknown-status texts)."""
    rows = []
    for mpc, c in (m.get("solver_status") or {}).items():
        text = ", ".join(f"{k} {c[k]}" for k in STATUS_CLASSES if c.get(k)) or "no steps"
        viol = c.get("max_iter_violation")
        if viol and viol.get("n"):
            text += f" (max_iter violation max {viol['max']:.3g}, median {viol['median']:.3g})"
        rows.append([f"{mpc} MPC steps by status", text])
        if c["failure_messages"]:
            rows.append([f"{mpc} MPC failure messages", _short(c["failure_messages"])])
        if c["other_statuses"]:
            rows.append([f"{mpc} MPC other statuses", _short(c["other_statuses"])])
    return rows


def _axes(values: dict[str, float | None], digits: int) -> str:
    """'x, y, z' of per-axis values; '–' for one that is missing (a run without tracking
    steps, a non-finite model output)."""
    return ", ".join("–" if v is None else f"{v:.{digits}f}" for v in values.values())


def summary_table(m: dict[str, Any]) -> Table:
    """Uncertainty, solver timing and safety counts of the run."""
    table = Table("Run summary", ["quantity", "value"], digits=3)
    st = m["solve_time"]

    def ms(which: str) -> str:
        s = st[which]
        if s["median_ms"] is None:
            return "–"
        return f"{s['median_ms']:.2f} / {s['p95_ms']:.2f} / {s['max_ms']:.2f}"

    table.rows += [
        ["outcome", "completed" if m["completed"] else "STOPPED: " + m["stop_reason"]],
        [
            "tracking steps",
            str(m["n_steps"])
            if m.get("n_steps")
            else "no steps (no error, σ or timing to average)",
        ],
        ["mean ‖e‖ (mm, error window)", m["err_norm_mean_mm"]],
        ["tip feedback", str(m.get("feedback", "none"))],
        [
            "start posture |P̃ − P_d(0)| (mm)",
            "–" if m.get("start_residual_mm") is None else f"{m['start_residual_mm']:.2g}",
        ],
        ["mean σ_P x, y, z (mm)", _axes(m["sigma_p_mean_mm"], 4)],
        ["mean ‖σ_P‖ (mm)", m["sigma_p_norm_mean_mm"]],
        ["mean ‖σ_τ‖ (N·m)", m["sigma_tau_norm_mean"]],
        ["mean |P_true − P̃| x, y, z (mm)", _axes(m["model_err_mean_mm"], 3)],
        ["primary solve median / p95 / max (ms)", ms("primary")],
        ["secondary solve median / p95 / max (ms)", ms("secondary")],
        ["control step median / p95 / max (ms)", ms("step")],
        *status_rows(m),
        ["plan sources", ", ".join(f"{k} {v}" for k, v in m["sources"].items())],
        ["fallback steps (not " + str(m.get("nominal_source")) + ")", str(m["fallbacks"])],
        ["clamped commands", str(m["clamped"])],
        [
            "commands rejected by the backend (tracking / all)",
            f"{m.get('rejected_track_commands', '?')} of {m['n_steps']} / {m['rejected_commands']}",
        ],
        ["max |θ| / bound per motor", _vs_bound(m["theta_max"], m["position_bound"])],
        ["max |θ̇| / bound per motor (rad/s)", _vs_bound(m["vel_max"], m["velocity_bound"])],
        ["max |τ| (true) / bound per motor (N·m)", _vs_bound(m["tau_max"], m["torque_bound"])],
        ["bound violations", "yes" if m["any_violation"] else "none"],
    ]
    return table
