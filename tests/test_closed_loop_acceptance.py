"""Closed-loop acceptance of Hi-MPC on a small trained model (issue: closed-loop accuracy).

A smoke dataset and model (the default alternating link-length errors, as the other smoke pipeline
tests), then Hi-MPC runs through the real CLI on the DART backend. The budgets are stated
here and checked from the run artifact (metrics.json and the MCAP log), so a secondary
that fails, a bound that gives way or a task equality that is not held fails the test.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from cli_helpers import himpc, last_line, smoke_store
from mcap.reader import make_reader

FALLBACK_BUDGET = 0.10
"""Largest share of tracking steps not driven by the secondary's plan [-]."""
TASK_TOLERANCE = 1e-6
"""Task equality (6g) of every converged secondary step, scaled rows (mm) [-]."""
ERROR_BOUND_MM = 3.0
"""Mean true-tip error norm over the run [mm] (the smoke model is rough: ~1.4 mm)."""
DEFAULT_MODEL_FALLBACKS = 3
"""Most fallback steps of the default model's square (measured: 0 of 377)."""
DEFAULT_MODEL_ERROR_MM = 1.0
"""Mean true-tip error norm over the error window, default model's square [mm] (0.44)."""


@pytest.fixture(scope="module")
def root(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("acceptance") / "store"
    smoke_store(path)
    return path


@pytest.fixture(scope="module")
def default_root(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A store with the default dataset and model (the paper's circles collection and
    BNN sizes, ~1 min to build): the model ``himpc reproduce`` controls with."""
    path = tmp_path_factory.mktemp("acceptance_default") / "store"
    for args in (["collect"], ["train-bnn"]):
        result = himpc(*args, f"paths.root={path}")
        assert result.exit_code == 0, result.stdout + result.stderr
    return path


def run(root: Path, *overrides: str) -> tuple[dict[str, Any], list[dict[str, Any]]]:
    result = himpc("track", "controller=himpc", f"paths.root={root}", *overrides)
    assert result.exit_code == 0, result.stdout + result.stderr
    folder = root / "runs" / last_line(result)
    metrics = json.loads((folder / "metrics.json").read_text())
    steps = []
    with open(folder / "log.mcap", "rb") as f:
        for _, _channel, message in make_reader(f).iter_messages(topics=["/mpc"]):
            steps.append(json.loads(message.data))
    return metrics, steps


def check_run(metrics: dict[str, Any], steps: list[dict[str, Any]]) -> None:
    assert metrics["completed"], metrics["stop_reason"]
    assert metrics["any_violation"] is False, metrics["violations"]
    track = [s for s in steps if s["source"] not in ("approach",)]
    n = len(track)
    assert n > 10
    fallbacks = sum(s["source"] != "secondary" for s in track)
    assert fallbacks <= FALLBACK_BUDGET * n, metrics["solver_status"]
    for s in track:
        sec = s["secondary"]
        if sec["status"] == "converged":
            assert sec["violation"] <= TASK_TOLERANCE, sec
    assert metrics["err_norm_mean_all_mm"] <= ERROR_BOUND_MM


@pytest.mark.slow
def test_circle_himpc_acceptance(root: Path) -> None:
    metrics, steps = run(root, "path=circle", "path.duration=8")
    check_run(metrics, steps)
    status = metrics["solver_status"]["secondary"]
    assert status["failed"] == 0 and status["converged"] >= 0.9 * metrics["n_steps"]
    assert np.isfinite(metrics["err_norm_mean_all_mm"])


@pytest.mark.slow
def test_square_himpc_acceptance_on_the_default_model(default_root: Path) -> None:
    """The 20 mm square from home on the default model: the budgets above, and this
    model's own (measured 2026-12-22: every secondary solve converged, mean error 0.44 mm
    over the error window, 0.83 mm over the run, largest true torque 1.28 N·m)."""
    metrics, steps = run(default_root, "path=square")
    check_run(metrics, steps)
    assert metrics["solver_status"]["secondary"]["failed"] == 0
    assert metrics["fallbacks"] <= DEFAULT_MODEL_FALLBACKS, metrics["solver_status"]
    assert metrics["err_norm_mean_mm"] <= DEFAULT_MODEL_ERROR_MM


@pytest.mark.slow
def test_square_himpc_acceptance(root: Path) -> None:
    """The square from home on the smoke model, positioned in the data's posture family
    first (``run.home_branch=data``): the budgets above."""
    metrics, steps = run(root, "path=square", "path.duration=25")
    check_run(metrics, steps)
