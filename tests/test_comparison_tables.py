"""The comparison tables from HAND-MADE run metrics, cell by cell: Tables II and V, the
Fig. 4 comparison, the solver-status table, the trends (n/a paper cells for the
pseudo-inverse, missing ``any_violation`` → unknown, mostly rejected runs excluded, runs
stopped at the cap named), feedback variants as their own controller, the weights note."""

from __future__ import annotations

import copy
from pathlib import Path
from typing import Any

import pytest

from himpc_cli.comparison.gather import RunInfo, controller_key, controller_label
from himpc_cli.comparison.real import REAL_NOTE
from himpc_cli.comparison.report import report_markdown, runs_table
from himpc_cli.comparison.status_counts import globalisation, upgrade_counts
from himpc_cli.comparison.tables import (
    TREND_NOTE,
    fig4_table,
    solver_table,
    table_ii,
    table_v,
    trends_table,
    weights_notes,
)
from himpc_cli.control.status import FAILED
from himpc_cli.report.paper_reference import CIRCLE_WEIGHTS, TABLE_V_NA
from himpc_cli.tracking.metrics import STATUS_CLASSES

MOTORS = ["roll", "elbow1", "elbow2", "pitch", "yaw"]
PATHS = {
    "circle": {"shape": "circle", "size": 0.015, "duration": 60.0, "start": "on_path"},
    "square": {"shape": "square", "size": 0.02, "duration": 75.0, "start": "home"},
    "circle10": {"shape": "circle", "size": 0.01, "duration": 30.0, "start": "home"},
}
WEIGHTS = {
    "position": [1e7, 1e7, 1e7],
    "scaling": 10.0,
    "torque": [10.0],
    "velocity": [0.1],
    "slack": [1e8],
    "variance": [1e10, 1e10, 1e10],
}


def status(
    converged: int,
    failed: int = 0,
    skipped: int = 0,
    other: int = 0,
    messages: dict[str, int] | None = None,
) -> dict[str, Any]:
    return {
        "steps": converged + failed + skipped + other,
        "converged": converged,
        "max_iter": 0,
        "line_search": 0,
        "failed": failed,
        "skipped": skipped,
        "other": other,
        "failure_messages": messages or {},
        "other_statuses": {"odd": other} if other else {},
        "max_iter_violation": None,
    }


def make_run(
    run_id: str,
    controller: str,
    role: str,
    *,
    feedback: str | None = None,
    err_mean: tuple[float, float, float] = (0.5, 0.5, 0.5),
    err_max: tuple[float, float, float] = (1.0, 1.0, 1.0),
    err_norm: float = 1.0,
    vel: float = 1.0,
    tau: float = 0.5,
    any_violation: bool | None = False,
    completed: bool = True,
    n_steps: int = 10,
    rejected: int = 0,
    fallbacks: int = 0,
    sigma_p: float = 0.01,
    sigma_tau: float = 1.0,
    weights: dict[str, Any] | None = None,
    **extra: Any,
) -> RunInfo:
    """A run as ``gather.load_run`` returns it, from hand-made metrics."""
    duration = PATHS[role]["duration"]
    metrics: dict[str, Any] = {
        "controller": controller,
        "completed": completed,
        "T": duration,
        "T_act": duration + 3.0 if completed else None,
        "s_mean": 0.9,
        "n_steps": n_steps,
        "n_approach_steps": 3,
        "err_mean_mm": dict(zip("xyz", err_mean, strict=True)),
        "err_max_mm": dict(zip("xyz", err_max, strict=True)),
        "err_norm_mean_mm": err_norm,
        "motors": MOTORS,
        "velocity_bound": [100.0] * 5,
        "torque_bound": [10.0] * 5,
        "vel_max": [vel] * 5,
        "tau_max": [tau] * 5,
        "sigma_p_mean_mm": {"x": sigma_p, "y": sigma_p, "z": sigma_p},
        "sigma_p_norm_mean_mm": sigma_p,
        "sigma_tau_norm_mean": sigma_tau,
        "fallbacks": fallbacks,
        "clamped": 0,
        "rejected_commands": rejected,
        "rejected_track_commands": rejected,
        "solver_status": (
            {}
            if controller == "pinv"
            else {"primary": status(n_steps)}
            if controller == "primary"
            else {"primary": status(n_steps), "secondary": status(n_steps)}
        ),
    }
    if any_violation is not None:
        metrics["any_violation"] = any_violation
    metrics.update(extra)
    ctrl: dict[str, Any] = {
        "kind": controller,
        "primary": {"weights": copy.deepcopy(weights or WEIGHTS)},
        "secondary": {"weights": copy.deepcopy(weights or WEIGHTS)},
    }
    if feedback is not None:
        ctrl["feedback"] = feedback
    manifest = {
        "controller": controller,
        "path": PATHS[role],
        "robot": {"name": "micro_iges"},
        "lineage": {"model": "md-x", "dataset": "ds-x"},
    }
    return RunInfo(
        run_id, Path("/nonexistent"), manifest, metrics, {"controller": ctrl, "path": PATHS[role]}
    )


def study() -> list[RunInfo]:
    return [
        make_run(
            "run-c-p",
            "primary",
            "circle",
            err_mean=(0.2, 0.3, 0.7),
            err_max=(5.0, 1.0, 1.0),
            tau=76.5,
            any_violation=True,
            model_err_mean_mm={"x": 0.25, "y": 0.35, "z": 0.75},
        ),
        make_run(
            "run-c-h",
            "himpc",
            "circle",
            err_mean=(0.3, 0.4, 0.8),
            err_max=(3.0, 1.0, 1.0),
            err_norm=2.0,
        ),
        make_run(
            "run-c-hf",
            "himpc",
            "circle",
            feedback="tip",
            err_mean=(0.1, 0.1, 0.1),
            err_max=(0.5, 0.5, 0.5),
            err_norm=0.2,
            any_violation=True,
        ),
        make_run(
            "run-s-p",
            "primary",
            "square",
            err_max=(14.0, 9.0, 4.0),
            any_violation=None,
            violation_steps={"position": 0, "torque": 2, "velocity": 0},
        ),
        make_run(
            "run-s-h", "himpc", "square", err_max=(2.0, 1.5, 1.0), completed=False, fallbacks=3
        ),
        make_run("run-c10-p", "primary", "circle10", sigma_p=0.01, sigma_tau=10.0, feedback="none"),
        make_run("run-c10-h", "himpc", "circle10", sigma_p=0.03, sigma_tau=0.5),
        make_run("run-pi-c", "pinv", "circle", rejected=8, err_norm=9.0),
        make_run("run-pi-s", "pinv", "square", rejected=5, err_norm=3.0),
    ]


def cells(table: Any) -> list[list[str]]:
    return [list(map(str, row)) for row in table.display().rows]


def test_controller_keys_and_labels() -> None:
    assert controller_key("himpc", None) == "himpc"
    assert controller_key("himpc", "none") == "himpc"
    assert controller_key("himpc", "tip") == "himpc+tip"
    assert controller_label("himpc+tip") == "Hi-MPC + tip feedback"
    assert controller_label("primary+tip") == "MPC 1 + tip feedback"
    runs = {r.run_id: r for r in study()}
    assert runs["run-c-hf"].key == "himpc+tip" and runs["run-c-h"].key == "himpc"
    assert runs["run-c10-p"].key == "primary"  # feedback: none is the plain kind
    assert runs["run-pi-c"].mostly_rejected and not runs["run-pi-s"].mostly_rejected
    assert runs["run-pi-c"].flags() == ["rejected 8 of 10 commands"]
    assert runs["run-s-p"].flags() == ["bounds unknown"]
    assert runs["run-s-h"].flags() == ["stopped at the cap", "3 fallback steps"]


def test_table_ii_rows_and_feedback_variant() -> None:
    a, b = table_ii(study())
    rows = cells(a)
    assert [r[:4] for r in rows] == [
        ["Circle", "MPC 1", "run-c-p", ""],
        ["Circle", "Hi-MPC", "run-c-h", ""],
        ["Circle", "Hi-MPC + tip feedback", "run-c-hf", ""],
        ["Square", "MPC 1", "run-s-p", "bounds unknown"],
        ["Square", "Hi-MPC", "run-s-h", "stopped at the cap; 3 fallback steps"],
    ]
    assert rows[0][4:] == [
        "60.00 (60.00)",
        "63.00 (63.70)",
        "0.90 (0.94)",
        "0.20 (0.29)",
        "0.30 (0.31)",
        "0.70 (0.78)",
        "5.00 (3.20)",
        "1.00 (4.01)",
        "1.00 (5.10)",
    ]
    # the feedback run has no paper value and does not borrow Hi-MPC's
    assert rows[2][4:] == ["60.00", "63.00", "0.90", "0.10", "0.10", "0.10", "0.50", "0.50", "0.50"]
    assert rows[4][4:6] == ["75.00 (75.00)", "stopped (78.00)"]
    brows = cells(b)
    assert brows[0][4:10] == [
        "±100 (±100)",
        "1.00 (42.70)",
        "1.00 (48.40)",
        "1.00 (25.20)",
        "1.00 (45.90)",
        "1.00 (52.50)",
    ]
    assert brows[0][10:] == [
        "±10 (±10)",
        "76.50* (1.17)",
        "76.50* (76.60*)",
        "76.50* (33.90*)",
        "76.50* (17.70*)",
        "76.50* (0.50)",
    ]
    assert brows[2][4:] == ["±100", *["1.00"] * 5, "±10", *["0.50"] * 5]
    csv = a.csv_table()
    assert csv.header[:4] == ["Shape", "Control", "Run", "Flags"]
    assert csv.rows[2][1] == "Hi-MPC + tip feedback" and csv.rows[2][5] is None


def test_table_v_marks_real_robot_and_rejections() -> None:
    table = table_v(study())
    rows = cells(table)
    assert [r[:4] for r in rows] == [
        ["Circle", "Classical", "run-pi-c", "rejected 8 of 10 commands"],
        ["Circle", "Hi-MPC", "run-c-h", ""],
        ["Circle", "Hi-MPC + tip feedback", "run-c-hf", ""],
        ["Square", "Classical", "run-pi-s", "rejected 5 of 10 commands"],
        ["Square", "Hi-MPC", "run-s-h", "stopped at the cap; 3 fallback steps"],
        ["10 mm circle", "Hi-MPC", "run-c10-h", ""],
    ]
    assert rows[0][4] == "0.50 (1.91)" and rows[1][4] == "0.30 (0.82)"
    assert rows[2][4:] == ["0.10", "0.10", "0.10", "0.50", "0.50", "0.50"]
    assert "REAL robot" in table.note


def test_fig4_table_and_ratio() -> None:
    rows = cells(fig4_table(study()))
    assert rows[0] == [
        "MPC 1",
        "run-c10-p",
        "",
        "0.010",
        "0.010",
        "0.010",
        "0.010",
        "10.000 (18.760)",
        "1.000",
    ]
    assert rows[1] == [
        "Hi-MPC",
        "run-c10-h",
        "",
        "0.030",
        "0.030",
        "0.030",
        "0.030",
        "0.500 (0.610)",
        "1.000",
    ]
    assert rows[2] == [
        "ratio MPC 1 / Hi-MPC",
        "",
        "",
        "–",
        "–",
        "–",
        "0.333",
        "20.000 (30.754)",
        "1.000",
    ]


BOUNDS_OURS = "max ∣τ∣ 0.50 of ±10 N·m, max ∣θ̇∣ 1.0 of ±100 rad/s"
EXPECTED_TRENDS = [
    [
        "Circle: Hi-MPC keeps every bound",
        "Table II(b)",
        "yes (yes)",
        f"{BOUNDS_OURS} (max ∣τ∣ 4.14 of ±10, max ∣θ̇∣ 11.3 of ±100)",
    ],
    [
        "Circle: MPC 1 violates a bound",
        "Table II(b)",
        "yes (yes)",
        "max ∣τ∣ 76.50 of ±10 N·m, max ∣θ̇∣ 1.0 of ±100 rad/s "
        "(max ∣τ∣ 76.60 of ±10, max ∣θ̇∣ 52.5 of ±100)",
    ],
    [
        "Circle: Hi-MPC max ∣e∣ < MPC 1 max ∣e∣",
        "Table II(a)",
        "yes (yes)",
        "3.00 vs 5.00 mm (3.20 vs 5.10 mm)",
    ],
    [
        "Square: Hi-MPC keeps every bound",
        "Table II(b)",
        "yes (run-s-h stopped at the cap) (yes)",
        f"{BOUNDS_OURS} (max ∣τ∣ 1.17 of ±10, max ∣θ̇∣ 2.6 of ±100)",
    ],
    [
        "Square: MPC 1 violates a bound",
        "Table II(b)",
        "unknown (no any_violation in run-s-p metrics) (yes)",
        f"{BOUNDS_OURS}, 2 steps beyond the torque bound (max ∣τ∣ 94.20 of ±10, max ∣θ̇∣ "
        "100.0 of ±100)",
    ],
    [
        "Square: Hi-MPC max ∣e∣ < MPC 1 max ∣e∣",
        "Table II(a)",
        "yes (run-s-h stopped at the cap) (yes)",
        "2.00 vs 14.00 mm (4.20 vs 14.50 mm)",
    ],
    [
        "Circle: MPC 1 mean ∣e∣ < Hi-MPC on every axis",
        "Table II(a), Sec. IV-A-2 text",
        "yes (yes)",
        "∣e∣ 0.20/0.30/0.70 vs 0.30/0.40/0.80 mm; BNN error 0.25/0.35/0.75 vs –/–/– mm; "
        "mean ‖σ_P‖ 0.01 vs 0.01 mm (∣e∣ 0.29/0.31/0.78 vs 0.36/0.34/0.89 mm)",
    ],
    [
        "10 mm circle: Hi-MPC mean ‖σ_τ‖ < MPC 1",
        "Sec. IV-A-2 text",
        "yes (yes)",
        "0.500 vs 10.000 N·m (20.0×) (0.61 vs 18.76 N·m (30.8×))",
    ],
    [
        "10 mm circle: Hi-MPC mean ‖σ_P‖ < MPC 1",
        "Sec. IV-A-2 text, Fig. 4 (qualitative)",
        "no (yes)",
        "0.03 vs 0.01 mm (0.3×)",
    ],
    [
        "Circle: Hi-MPC mean ‖e‖ < pseudo-inverse",
        "Table V (real robot only)",
        f"excluded: run-pi-c rejected 8 of 10 commands ({TABLE_V_NA})",
        "2.00 vs 9.00 mm",
    ],
    [
        "Square: Hi-MPC mean ‖e‖ < pseudo-inverse",
        "Table V (real robot only)",
        f"yes (run-s-h stopped at the cap) ({TABLE_V_NA})",
        "1.00 vs 3.00 mm",
    ],
    [
        "10 mm circle: Hi-MPC mean ‖e‖ < pseudo-inverse",
        "Table V (real robot only)",
        f"– ({TABLE_V_NA})",
        "–",
    ],
]


def test_trends_exact_cells() -> None:
    assert cells(trends_table(study())) == EXPECTED_TRENDS


def test_trends_never_count_a_rejected_or_unknown_run_as_a_win() -> None:
    runs = [
        make_run("run-c-p", "primary", "circle", any_violation=True),
        make_run("run-c-h", "himpc", "circle", rejected=10, err_max=(0.1, 0.1, 0.1)),
        make_run("run-s-h", "himpc", "square", any_violation=None),
        make_run("run-s-p", "primary", "square", n_steps=0, rejected=0),
        make_run("run-pi-s", "pinv", "square", rejected=10, n_steps=10, err_norm=50.0),
    ]
    rows = {r[0]: r[2] for r in cells(trends_table(runs))}
    assert rows["Circle: Hi-MPC keeps every bound"] == (
        "excluded: run-c-h rejected 10 of 10 commands (yes)"
    )
    assert rows["Circle: Hi-MPC max ∣e∣ < MPC 1 max ∣e∣"] == (
        "excluded: run-c-h rejected 10 of 10 commands (yes)"
    )
    assert rows["Square: Hi-MPC keeps every bound"] == (
        "unknown (no any_violation in run-s-h metrics) (yes)"
    )
    assert rows["Square: MPC 1 violates a bound"] == ("excluded: run-s-p no tracking step (yes)")
    assert rows["Square: Hi-MPC mean ‖e‖ < pseudo-inverse"] == (
        f"excluded: run-pi-s rejected 10 of 10 commands ({TABLE_V_NA})"
    )
    assert rows["10 mm circle: Hi-MPC mean ‖σ_τ‖ < MPC 1"] == "– (yes)"
    assert rows.pop("Circle: MPC 1 violates a bound") == "yes (yes)"  # run-c-p: a real result
    for value in rows.values():
        assert not value.startswith(("yes", "no")), rows
    # a feedback run never stands in for the missing plain Hi-MPC
    fb = [
        make_run("run-c-p", "primary", "circle", any_violation=True),
        make_run("run-c-hf", "himpc", "circle", feedback="tip"),
    ]
    rows = {r[0]: r[2] for r in cells(trends_table(fb))}
    assert rows["Circle: Hi-MPC keeps every bound"] == "– (yes)"


def counts(**classes: int) -> dict[str, Any]:
    """A ``solver_status`` entry as today's ``tracking/metrics.py`` writes it."""
    out: dict[str, Any] = dict.fromkeys(STATUS_CLASSES, 0)
    out.update(classes)
    out["steps"] = sum(classes.values())
    out["failed"] = sum(out[s.value] for s in FAILED)
    out.update(failure_messages={}, other_statuses={}, max_iter_violation=None)
    return out


def by_column(table: Any) -> dict[str, dict[str, str]]:
    """Run id → {value column header: cell} of the solver table."""
    header = table.display().header
    return {row[2]: dict(zip(header[4:], row[4:], strict=True)) for row in cells(table)}


def test_solver_status_table() -> None:
    prim = counts(converged=8, qp_failed=2)
    prim["failure_messages"] = {"qp_failed: x": 2}
    sec = counts(converged=5, trust_region_collapsed=1, skipped=2, other=2)
    sec["other_statuses"] = {"odd": 2}
    runs = [
        make_run(
            "run-c-h",
            "himpc",
            "circle",
            fallbacks=2,
            rejected=1,
            solver_status={"primary": prim, "secondary": sec},
        ),
        make_run("run-pi-c", "pinv", "circle", rejected=8),
        make_run("run-old", "primary", "square", solver_status=None),
    ]
    runs[0].config["controller"]["primary"]["solver"] = {
        "max_iterations": 2,
        "extra_iterations_infeasible": 2,
    }
    del runs[2].metrics["solver_status"]
    del runs[2].metrics["rejected_track_commands"]
    table = solver_table(runs)
    assert table.display().header[4:] == [
        "steps",
        "primary SQP iterations/step (by design)",
        "primary: converged",
        "primary: max iter",
        "primary: QP failed",
        "secondary: converged",
        "secondary: max iter",
        "secondary: trust region collapsed",
        "secondary: skipped",
        "secondary: other",
        "fallbacks",
        "clamped",
        "rejected",
    ]
    rows = cells(table)
    assert rows[0] == [
        "Circle",
        "Hi-MPC",
        "run-c-h",
        "rejected 1 of 10 commands; 2 fallback steps",
        *["10", "2 (+2)", "8", "0", "2", "5", "0", "1", "2", "2", "2", "0", "1"],
    ]
    assert rows[1][4:] == ["10", "–", *["–"] * 8, "0", "0", "8"]
    # an old run: no accounting recorded → '?', never zeros
    assert rows[2][4:] == ["10", "?", *["?"] * 8, "0", "0", "?"]
    assert "run-c-h primary failed: 2× 'qp_failed: x'" in table.note
    assert "run-c-h secondary other: 2× 'odd'" in table.note
    # the primary's budget is explained as by design, every class named
    assert "BY DESIGN the primary" in table.note and "trust region collapsed" in table.note
    assert "line search exhausted" in table.note and "Older metrics" not in table.note


def test_solver_table_reads_old_metrics() -> None:
    """metrics.json written before the status enum (``line_search`` and ``failed`` by
    text prefix): the line-search count goes to the status the MPC's globalisation ends
    with, the failures are split by their kept texts."""
    old_prim = status(5, failed=3, messages={"failed: QP x": 2, "failed: RuntimeError: no": 1})
    old_prim["line_search"], old_prim["steps"] = 1, 9
    old_sec = status(4, skipped=3)
    old_sec["line_search"], old_sec["steps"] = 2, 9
    run = make_run(
        "run-old",
        "himpc",
        "circle",
        n_steps=9,
        solver_status={"primary": old_prim, "secondary": old_sec},
    )
    run.config["controller"]["primary"]["solver"] = {"globalisation": "line_search"}
    run.config["controller"]["secondary"]["solver"] = {"globalisation": "trust_region"}
    table = solver_table([run])
    row = by_column(table)["run-old"]
    assert row["primary: converged"] == "5" and row["primary: line search exhausted"] == "1"
    assert row["primary: QP failed"] == "2" and row["primary: raised"] == "1"
    assert row["secondary: trust region collapsed"] == "2"
    assert "secondary: line search exhausted" not in row
    assert row["secondary: skipped"] == "3"
    assert "Older metrics (before the status enum): run-old primary, run-old secondary" in (
        table.note
    )
    up = upgrade_counts(old_prim, "line_search")
    assert "line_search" not in up and up["failed"] == 3
    assert up["failure_messages"] == {"qp_failed: x": 2, "raised: RuntimeError: no": 1}
    assert sum(up[k] for k in STATUS_CLASSES) == up["steps"] == 9
    # an old secondary without globalisation in its config: the secondary's default
    assert upgrade_counts(old_sec, globalisation({}, "secondary"))["trust_region_collapsed"] == 2
    assert globalisation({}, "primary") == "line_search"
    # today's entries pass unchanged
    assert upgrade_counts(counts(converged=3), "line_search") == counts(converged=3)


def test_weights_note_names_runs_on_the_circle_weights() -> None:
    other = {**WEIGHTS, "scaling": 5.0}
    runs = [
        make_run("run-c-h", "himpc", "circle"),
        make_run("run-s-h", "himpc", "square"),
        make_run("run-c10-p", "primary", "circle10", weights=other),
        make_run("run-pi-s", "pinv", "square"),
    ]
    notes = weights_notes(runs)
    assert "published only the circle's" in notes[0]
    assert "W_scaling = 10" in notes[0] and len(CIRCLE_WEIGHTS) == 6
    assert (
        notes[1].startswith("These square and 10 mm circle runs use the circle's")
        and ("run-s-h (Square, Hi-MPC)" in notes[1])
        and "run-c-h" not in notes[1]
    )
    assert notes[2] == (
        "Runs with their own weights (differing from the circle's in): "
        "run-c10-p (10 mm circle, MPC 1: scaling)."
    )
    assert weights_notes([make_run("run-pi-s", "pinv", "square")]) == []


def test_report_shows_flags_solver_table_and_weights() -> None:
    runs = study()
    tables = [("solver_status", solver_table(runs)), ("trends", trends_table(runs))]
    text = report_markdown("T", runs, tables, [])
    assert "## Controller weights" in text and "unpublished" in text
    assert "Solver status" in text and TABLE_V_NA in text
    provenance = {r[0]: r for r in runs_table(runs).rows}
    assert provenance["run-pi-c"][2] == "Pseudo-inverse"
    assert provenance["run-pi-c"][5] == "completed; rejected 8 of 10 commands"
    assert provenance["run-c-hf"][2] == "Hi-MPC + tip feedback"
    assert provenance["run-s-h"][5] == "stopped at the cap; 3 fallback steps"


@pytest.mark.parametrize("drop", ["any_violation"])
def test_missing_any_violation_is_unknown_not_kept(drop: str) -> None:
    run = make_run("run-c-h", "himpc", "circle")
    del run.metrics[drop]
    rows = {r[0]: r[2] for r in cells(trends_table([run]))}
    assert rows["Circle: Hi-MPC keeps every bound"].startswith("unknown")


def test_latest_selection_keeps_feedback_variants_apart(tmp_path: Path) -> None:
    import json

    import yaml

    from himpc_cli.comparison.gather import gather_latest
    from himpc_cli.store import ArtifactStore

    store = ArtifactStore(tmp_path)
    robot = make_run("run-0", "himpc", "circle").manifest["robot"]
    # the runs' parents, as lineage is checked when a run is used
    store.write_artifact("datasets", "ds-x", {"samples.npz": b""}, {"robot": robot})
    store.write_artifact(
        "models", "md-x", {"weights.npz": b""}, {"robot": robot, "lineage": {"dataset": "ds-x"}}
    )
    for run_id, feedback in (
        ("run-000000000001", None),
        ("run-000000000002", "tip"),
        ("run-000000000003", "none"),
    ):
        run = make_run(run_id, "himpc", "circle", feedback=feedback)
        ctrl = {"kind": "himpc"} if feedback is None else {"kind": "himpc", "feedback": feedback}
        manifest = {**run.manifest, "config": {"controller": ctrl, "backend": {"name": "dart"}}}
        store.write_artifact(
            "runs",
            run_id,
            {
                "metrics.json": json.dumps(run.metrics).encode(),
                "config.yaml": yaml.safe_dump(run.config).encode(),
                "log.mcap": b"",
            },
            manifest,
        )
    runs = gather_latest(store, [])
    # run 1 (no key) and run 3 (none) are the same plain Hi-MPC: the newer one wins
    assert sorted((r.run_id, r.key) for r in runs) == [
        ("run-000000000002", "himpc+tip"),
        ("run-000000000003", "himpc"),
    ]


def test_path_label_names_the_rolled_home_posture() -> None:
    """A run started from the rolled straight posture says so in the report's provenance;
    one from θ = 0 (or an older run without ``home_posture``) reads as before."""
    from himpc_cli.comparison.gather import RunInfo

    path = {"shape": "square", "size": 0.02, "duration": 75.0, "start": "home"}

    def label(metrics: dict) -> str:
        return RunInfo("run-x", Path("/nonexistent"), {"path": path}, metrics, {}).path_label()

    assert label({"home_posture": [24.27, 0.0, 0.0, 0.0, 0.0]}) == (
        "square 20 mm, T = 75 s, from home rolled to θ = (24.3, 0, 0, 0, 0) rad"
    )
    assert label({"home_posture": [0.0] * 5}) == "square 20 mm, T = 75 s, from home"
    assert label({}) == "square 20 mm, T = 75 s, from home"


def test_report_states_the_caveat_once() -> None:
    runs = study()
    ii = table_ii(runs)
    assert ii is not None
    tables = [
        ("table_II_a", ii[0]),
        ("table_II_b", ii[1]),
        ("solver_status", solver_table(runs)),
        ("fig4_uncertainty", fig4_table(runs)),
        ("table_V", table_v(runs)),
        ("trends", trends_table(runs)),
    ]
    text = report_markdown("T", runs, tables, [])
    assert text.count(TREND_NOTE) == 1
    assert text.index(TREND_NOTE) < text.index("## Tables")
    # each table's own note stays, and a table read on its own keeps the caveat
    assert "Errors over the error window" in text and "REAL robot" in text
    assert ii[0].display().note.startswith(TREND_NOTE)
    assert TREND_NOTE in ii[0].files("t")["t.md"].decode()


def test_real_report_table_v_caveat_is_the_real_robots() -> None:
    runs = [make_run("run-c-h", "himpc", "circle"), make_run("run-pi-c", "pinv", "circle")]
    table = table_v(runs, caveat=REAL_NOTE, real=True)
    assert table is not None
    note = table.display().note
    assert "V-REP" not in note and note.startswith(REAL_NOTE)
    assert "never ran the pseudo-inverse in simulation" not in note
    text = report_markdown("T", runs, [("table_V", table)], [], note=REAL_NOTE)
    assert "V-REP" not in text and text.count(REAL_NOTE) == 1
    # the simulation study's Table V keeps its V-REP caveat
    assert "V-REP" in table_v(runs).display().note
