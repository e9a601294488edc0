"""Closed-loop accounting from HAND-MADE step records: solver status classes per MPC
(each ``SolveStatus`` under its own name, older combined texts mapped onto them,
unknown statuses counted as ``other`` and listed), plan sources and fallbacks, clamped
and rejected commands, true bounds, and the sweep objective's penalties."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest

from himpc_cli.control.models import Bounds
from himpc_cli.control.status import SolveStatus, parse_status
from himpc_cli.stages.track import (
    FALLBACK_PENALTY_MM,
    INCOMPLETE_PENALTY_MM,
    NO_ERROR_MM,
    REJECTED_PENALTY_MM,
    VIOLATION_PENALTY_MM,
    objective,
)
from himpc_cli.tracking.config import TrackSettings
from himpc_cli.tracking.loop import RunRecord
from himpc_cli.tracking.metrics import (
    STATUS_CLASSES,
    compute_metrics,
    count_statuses,
    solver_accounting,
    status_class,
    summary_table,
)

N = 2
BOUNDS = Bounds(
    position=np.array([10.0, 5.0]), velocity=np.array([2.0, 2.0]), torque=np.array([1.0, 1.0])
)


def step(
    i: int,
    phase: str = "track",
    *,
    prim: str = "converged",
    sec: str = "converged",
    source: str = "secondary",
    clamped: bool = False,
    rejected: bool = False,
    theta: tuple[float, float] = (0.0, 0.0),
    theta_dot: tuple[float, float] = (0.0, 0.0),
    tau: tuple[float, float] = (0.0, 0.0),
    err: float = 0.001,
    **extra: Any,
) -> dict[str, Any]:
    """One full step record as ``tracking/loop.py`` writes it (2 motors)."""
    zero3, zero_n = np.zeros(3), np.zeros(N)
    row = {
        "step": i,
        "phase": phase,
        "time": 0.2 * i,
        "t": 0.2 * i,
        "path_time": 0.2 * i,
        "s": 1.0,
        "rejected": rejected,
        "reference": zero3,
        "tip_true": np.array([err, 0, 0]),
        "tip": zero3,
        "pred_tip": zero3,
        "pred_sigma": np.full(3, 1e-4),
        "theta": np.array(theta, float),
        "theta_dot": np.array(theta_dot, float),
        "theta_cmd": zero_n,
        "theta_dot_cmd": zero_n,
        "tau_true": np.array(tau, float),
        "tau": zero_n,
        "tau_pred": zero_n,
        "sigma_tau": np.full(N, 0.1),
        "target": zero3,
        "plan_tip": zero3,
        "plan_sigma": zero3,
        "plan_tau": zero_n,
        "plan_sigma_tau": zero_n,
        "slack": zero_n,
        "source": source,
        "clamped": clamped,
        "primary_status": prim,
        "primary_time": 0.01,
        "primary_iterations": 1,
        "secondary_status": sec,
        "secondary_time": 0.01,
        "secondary_iterations": 1,
        "tip_deviation": 0.0,
        "step_time": 0.02,
    }
    row.update(extra)
    return row


def record(steps: list[dict[str, Any]], completed: bool = True) -> RunRecord:
    rec = RunRecord(
        duration=1.0,
        dt=0.2,
        steps=steps,
        completed=completed,
        t_act=1.0 if completed else None,
        stop_reason="test",
        wall_time=1.0,
    )
    return rec


def metrics(
    steps: list[dict[str, Any]], kind: str = "himpc", completed: bool = True
) -> dict[str, Any]:
    return compute_metrics(
        record(steps, completed), BOUNDS, kind, "on_path", TrackSettings(), ["a", "b"]
    )


# ------------------------------------------------------------------ status classes
@pytest.mark.parametrize("member", list(SolveStatus))
def test_every_status_is_its_own_class(member: SolveStatus) -> None:
    assert status_class(member) == member.value
    assert parse_status(str(member)) == (member, "")
    assert STATUS_CLASSES.count(member.value) == 1


@pytest.mark.parametrize(
    ("status", "cls", "detail"),
    [
        # texts of records written before the enum
        ("converged", "converged", ""),
        ("max_iter", "max_iter", ""),
        ("line_search_failed", "line_search_exhausted", ""),
        ("line_search_failed: step 1e-9", "line_search_exhausted", "step 1e-9"),
        ("line_search_failed: trust region collapsed", "trust_region_collapsed", ""),
        ("failed: QP daqp -1", "qp_failed", "daqp -1"),
        ("failed: QP infeasible; elastic daqp -2", "qp_failed", "infeasible; elastic daqp -2"),
        ("failed: non-finite model output", "non_finite", ""),
        ("failed: RuntimeError: casadi says no", "raised", "RuntimeError: casadi says no"),
        ("failed: LinAlgError: singular KKT", "raised", "LinAlgError: singular KKT"),
        ("failed: Infeasible_Problem_Detected", "solver_failed", "Infeasible_Problem_Detected"),
        ("failed: constraint violation 0.1 after 3 it", "solver_failed", None),
        ("failed", "solver_failed", ""),
        ("skipped: primary failed", "skipped", "primary failed"),
        # today's values, with a detail kept apart
        ("qp_failed: daqp -1", "qp_failed", "daqp -1"),
        ("trust_region_collapsed", "trust_region_collapsed", ""),
        ("", "other", ""),
        ("Solve_Succeeded", "other", "Solve_Succeeded"),
        ("pinv", "other", "pinv"),
        ("converged ", "converged", ""),
    ],
)
def test_status_class(status: str, cls: str, detail: str | None) -> None:
    assert status_class(status) == cls
    member, text = parse_status(status)
    assert (member.value if member else "other") == cls
    if detail is not None:
        assert text == detail


def test_trust_region_collapse_is_not_a_line_search() -> None:
    c = count_statuses(
        [
            "line_search_failed: trust region collapsed",
            "line_search_failed",
            "trust_region_collapsed",
        ]
    )
    assert c["trust_region_collapsed"] == 2 and c["line_search_exhausted"] == 1
    assert "line_search" not in c


def test_count_statuses_keeps_texts_and_unknowns() -> None:
    statuses = [
        "converged",
        "max_iter",
        "max_iter",
        "qp_failed",
        "qp_failed",
        "failed: QP b",
        "line_search_exhausted",
        "trust_region_collapsed",
        "skipped",
        "weird",
        "weird",
        "",
        "raised",
    ]
    details = ["", "", "", "a", "a", "", "", "", "primary failed", "", "", "", "ValueError: x"]
    violations = [0.0, 0.25, 0.75, 9.0, 9.0, 9.0, 5.0, 4.0, math.nan, 1.0, 1.0, math.nan, 2.0]
    c = count_statuses(statuses, violations, details)
    assert c == {
        "steps": 13,
        "converged": 1,
        "max_iter": 2,
        "line_search_exhausted": 1,
        "trust_region_collapsed": 1,
        "qp_failed": 3,
        "non_finite": 0,
        "solver_failed": 0,
        "raised": 1,
        "skipped": 1,
        "other": 3,
        "failed": 4,
        "failure_messages": {"qp_failed: a": 2, "qp_failed: b": 1, "raised: ValueError: x": 1},
        "other_statuses": {"": 1, "weird": 2},
        "max_iter_violation": {"max": 0.75, "median": 0.5, "n": 2},
    }
    assert sum(c[k] for k in STATUS_CLASSES) == len(statuses)  # nothing dropped
    assert count_statuses(["max_iter"], None)["max_iter_violation"] is None
    assert count_statuses(["max_iter"], [math.nan])["max_iter_violation"] == {
        "max": None,
        "median": None,
        "n": 0,
    }


def test_solver_accounting_of_a_hand_made_himpc_run() -> None:
    skipped = {"sec": "skipped", "secondary_detail": "primary failed"}
    steps = [
        step(0, "approach", prim="", sec="", source="approach", rejected=True),
        step(1),
        step(2, prim="max_iter", sec="max_iter", source="secondary", primary_violation=2e-4),
        step(3, sec="qp_failed", secondary_detail="daqp -1", source="primary", clamped=True),
        step(4, prim="non_finite", **skipped, source="shifted_plan"),
        step(5, prim="line_search_exhausted", **skipped, source="hold", rejected=True),
        step(6, prim="mystery", sec="trust_region_collapsed", source="teleport"),
        # a step written before the enum: one combined text, no detail field
        step(7, prim="failed: QP daqp -2", sec="skipped: primary failed", source="hold"),
    ]
    acc = solver_accounting(record(steps), "himpc")
    prim, sec = acc["solver_status"]["primary"], acc["solver_status"]["secondary"]
    assert (
        prim["steps"],
        prim["converged"],
        prim["max_iter"],
        prim["line_search_exhausted"],
        prim["non_finite"],
        prim["qp_failed"],
        prim["failed"],
        prim["other"],
    ) == (7, 2, 1, 1, 1, 1, 2, 1)
    assert prim["failure_messages"] == {"non_finite": 1, "qp_failed: daqp -2": 1}
    assert prim["other_statuses"] == {"mystery": 1}
    # primary_violation only on step 2 (a max_iter step): the others read as unknown
    assert prim["max_iter_violation"] == {"max": 2e-4, "median": 2e-4, "n": 1}
    assert sec["max_iter_violation"] is None  # no secondary_violation field at all
    assert (
        sec["converged"],
        sec["max_iter"],
        sec["qp_failed"],
        sec["trust_region_collapsed"],
        sec["skipped"],
        sec["other"],
    ) == (1, 1, 1, 1, 3, 0)
    assert sec["failure_messages"] == {"qp_failed: daqp -1": 1}
    assert acc["failures"] == {"primary": 2, "secondary": 1}
    assert acc["sources"] == {
        "hold": 2,
        "primary": 1,
        "secondary": 2,
        "shifted_plan": 1,
        "teleport": 1,
    }
    assert acc["unknown_sources"] == ["teleport"]
    assert acc["nominal_source"] == "secondary" and acc["fallbacks"] == 5
    assert acc["clamped"] == 1
    assert acc["rejected_commands"] == 2 and acc["rejected_track_commands"] == 1


def test_mpcs_per_controller_kind() -> None:
    steps = [step(1, sec="", source="primary"), step(2, sec="", source="shifted_plan")]
    acc = solver_accounting(record(steps), "primary")
    assert list(acc["solver_status"]) == ["primary"]
    assert acc["fallbacks"] == 1 and acc["nominal_source"] == "primary"
    pinv = solver_accounting(record([step(1, prim="pinv", sec="", source="pinv")]), "pinv")
    assert pinv["solver_status"] == {} and pinv["fallbacks"] == 0


def test_bounds_are_true_values_against_each_bound() -> None:
    steps = [
        step(1, theta=(9.0, -5.5), theta_dot=(1.0, -2.5), tau=(0.5, 0.2)),
        step(2, theta=(1.0, 0.0), theta_dot=(0.0, 0.0), tau=(-1.5, 0.9)),
        step(3, theta=(0.0, 0.0), theta_dot=(0.0, 2.1), tau=(0.0, 0.0)),
    ]
    m = metrics(steps)
    assert m["theta_max"] == [9.0, 5.5] and m["vel_max"] == [1.0, 2.5]
    assert m["tau_max"] == [1.5, 0.9]
    assert m["violations"] == {
        "velocity": [False, True],
        "torque": [True, False],
        "position": [False, True],
    }
    assert m["n_violations"] == 3 and m["any_violation"] is True
    assert m["violation_steps"] == {"velocity": 2, "torque": 1, "position": 1}
    clean = metrics([step(1, theta=(9.9, 4.9), theta_dot=(2.0, -2.0), tau=(1.0, -1.0))])
    assert clean["any_violation"] is False and clean["n_violations"] == 0
    text = "\n".join(" ".join(map(str, r)) for r in summary_table(m).rows)
    assert "9.00/10, 5.50*/5" in text and "1.50*/1" in text


def test_summary_shows_status_counts_and_texts() -> None:
    m = metrics(
        [
            step(1),
            step(2, prim="failed: QP x", sec="skipped: primary failed", source="hold"),
            step(3, sec="odd status"),
        ]
    )
    rows = {r[0]: r[1] for r in summary_table(m).rows}
    # each class that has a step, under its own name (no lumped line_search / failed)
    assert rows["primary MPC steps by status"] == "converged 2, qp_failed 1"
    assert rows["secondary MPC steps by status"] == "converged 1, skipped 1, other 1"
    assert rows["primary MPC failure messages"] == "1× qp_failed: x"
    assert rows["secondary MPC other statuses"] == "1× odd status"
    assert rows["fallback steps (not secondary)"] == "1"


# ------------------------------------------------------------------ objective
CLEAN = {
    "completed": True,
    "err_norm_mean_mm": 1.25,
    "n_violations": 0,
    "fallbacks": 0,
    "rejected_track_commands": 0,
    "T": 6.0,
    "path_time_end": 6.0,
}


def test_objective_of_a_clean_run_is_the_mean_error() -> None:
    assert objective(CLEAN) == 1.25


def test_objective_penalties() -> None:
    assert objective({**CLEAN, "fallbacks": 7}) == pytest.approx(1.25 + 7 * FALLBACK_PENALTY_MM)
    assert objective({**CLEAN, "n_violations": 2}) == pytest.approx(1.25 + 2 * VIOLATION_PENALTY_MM)
    assert objective({**CLEAN, "rejected_track_commands": 3}) == pytest.approx(
        1.25 + 3 * REJECTED_PENALTY_MM
    )
    # stopped at the cap with 3 of 6 s of path tracked: 1000 · (1 + 0.5)
    incomplete = {**CLEAN, "completed": False, "path_time_end": 3.0}
    assert objective(incomplete) == pytest.approx(1.25 + INCOMPLETE_PENALTY_MM * 1.5)
    assert objective({**incomplete, "path_time_end": 0.0}) > objective(incomplete)
    everything = {**incomplete, "n_violations": 1, "fallbacks": 10, "rejected_track_commands": 2}
    assert objective(everything) == pytest.approx(
        1.25 + 1500.0 + VIOLATION_PENALTY_MM + 10 * FALLBACK_PENALTY_MM + 2 * REJECTED_PENALTY_MM
    )
    assert objective(incomplete) > objective({**CLEAN, "n_violations": 5})


def test_objective_is_finite_without_errors_and_reads_old_metrics() -> None:
    value = objective(
        {"completed": False, "T": 6.0, "err_norm_mean_mm": None, "err_norm_mean_all_mm": None}
    )
    assert math.isfinite(value) and value == NO_ERROR_MM + 2 * INCOMPLETE_PENALTY_MM
    assert objective({**CLEAN, "err_norm_mean_mm": None, "err_norm_mean_all_mm": 4.0}) == 4.0
    old = {
        "completed": True,
        "err_norm_mean_mm": 2.0,
        "fallbacks": 0,
        "rejected_commands": 1,
        "violations": {"velocity": [True, False], "torque": [True, True]},
    }
    assert objective(old) == pytest.approx(2.0 + 3 * VIOLATION_PENALTY_MM + REJECTED_PENALTY_MM)


def test_objective_from_hand_made_run_metrics() -> None:
    steps = [step(1, source="primary", err=0.002), step(2, err=0.002, theta_dot=(3.0, 0.0))]
    m = metrics(steps)
    assert m["err_norm_mean_mm"] == pytest.approx(2.0)
    assert objective(m) == pytest.approx(2.0 + VIOLATION_PENALTY_MM + FALLBACK_PENALTY_MM)


def test_failure_texts_grouped_for_display_only() -> None:
    steps = [
        step(1, sec="failed: constraint violation 0.00395 after 3 iterations", source="primary"),
        step(2, sec="failed: constraint violation 1.5e-05 after 3 iterations", source="primary"),
        step(3, sec="failed: QP 2", source="primary"),
    ]
    m = metrics(steps)
    assert m["solver_status"]["secondary"]["failure_messages"] == {
        "qp_failed: 2": 1,
        "solver_failed: constraint violation 0.00395 after 3 iterations": 1,
        "solver_failed: constraint violation 1.5e-05 after 3 iterations": 1,
    }
    rows = {r[0]: r[1] for r in summary_table(m).rows}
    assert rows["secondary MPC failure messages"] == (
        "1× qp_failed: 2; 2× solver_failed: constraint violation … after 3 iterations"
    )
