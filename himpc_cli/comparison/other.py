"""The table of runs on paths the paper has not (``polygon``, ``lemniscate``, ``helix``,
``waypoints``: role ``other``): the Table II metrics of each run, without paper values,
kept out of Table II so the paper's rows compare like with like."""

from __future__ import annotations

from himpc_cli.comparison.gather import RunInfo
from himpc_cli.comparison.tables import AXES, PairedTable, Value

OTHER_NOTE = (
    "Paths the paper has not (no paper values). Errors of the true tip over the "
    "error window (initial positioning excluded); max |θ|, |θ̇| and |τ| over "
    "every tracking step as a fraction of their bounds (> 1: beyond, marked *; "
    "|θ| ≥ 0.98 marked too); coverage: distance from the path to the nearest "
    "tip of the model's data, mean / max (mm); fallbacks: tracking steps not "
    "driven by the controller's nominal plan."
)


POSITION_NEAR_BOUND = 0.98
"""A motor position at or beyond this share of its bound is marked [-]."""


def _f(value: object) -> float | None:
    return None if value is None else float(value)  # type: ignore[arg-type]


def _fraction(values: list[float], bounds: list[float]) -> float | None:
    if not values or not bounds:
        return None
    return max(abs(float(v)) / float(b) for v, b in zip(values, bounds, strict=True))


def other_paths_table(runs: list[RunInfo]) -> PairedTable | None:
    """One row per run of role ``other`` (None if there is none)."""
    chosen = [r for r in runs if r.role == "other"]
    if not chosen:
        return None
    table = PairedTable(
        "Other paths: execution time, scaling, tip errors (mm) and bound use",
        ["Path", "Control", "Run", "Model", "Flags"],
        [
            "T (s)",
            "T_act (s)",
            "s̄",
            "∣ε̄_P∣ x",
            "y",
            "z",
            "∣ε_P∣max x",
            "y",
            "z",
            "mean ‖e‖",
            "cover mean",
            "cover max",
            "max θ/bound",
            "max θ̇/bound",
            "max τ/bound",
            "fallbacks",
        ],
        note=OTHER_NOTE,
        caveat="",
        csv_names=[
            "T_s",
            "T_act_s",
            "s_mean",
            *[f"err_mean_{a}_mm" for a in AXES],
            *[f"err_max_{a}_mm" for a in AXES],
            "err_norm_mean_mm",
            "coverage_mean_mm",
            "coverage_max_mm",
            "position_max_fraction",
            "vel_max_fraction",
            "tau_max_fraction",
            "fallbacks",
        ],
    )
    for run in chosen:
        m = run.metrics
        pos = _fraction(m.get("theta_max") or [], m.get("position_bound") or [])
        vel = _fraction(m.get("vel_max") or [], m.get("velocity_bound") or [])
        tau = _fraction(m.get("tau_max") or [], m.get("torque_bound") or [])
        table.rows.append(
            (
                [run.path_label(), run.label, run.run_id, run.model, "; ".join(run.flags())],
                [
                    Value(_f(m.get("T"))),
                    Value(_f(m.get("T_act")) if m.get("T_act") is not None else "stopped"),
                    Value(_f(m.get("s_mean"))),
                    *[Value(_f((m.get("err_mean_mm") or {}).get(x))) for x in AXES],
                    *[Value(_f((m.get("err_max_mm") or {}).get(x))) for x in AXES],
                    Value(_f(m.get("err_norm_mean_mm"))),
                    Value(_f(m.get("coverage_mean_mm"))),
                    Value(_f(m.get("coverage_max_mm"))),
                    Value(pos, None, pos is not None and pos >= POSITION_NEAR_BOUND),
                    Value(vel, None, vel is not None and vel > 1.0),
                    Value(tau, None, tau is not None and tau > 1.0),
                    Value(_f(m.get("fallbacks"))),
                ],
            )
        )
    return table
