"""Motor position bounds along a path: the pre-run roll check (``tracking/prerun.py``),
the secondary MPC's bound cost (``position_bound``, ``bound_band``) and the data coverage
a track reports before its run."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from cli_helpers import himpc, last_line, smoke_store

from himpc_cli.control import PathConfig, make_path
from himpc_cli.errors import UserError
from himpc_cli.robot.config import RobotConfig
from himpc_cli.robot.model import RobotModel
from himpc_cli.tracking.config import TrackSettings
from himpc_cli.tracking.prerun import motor_limit_check
from himpc_cli.tracking.setup import check_workspace

HELIX = ["path=helix", "path.turns=2", "path.duration=60", "path.rise=0.002"]
"""Two turns about the shaft: 377 rad of roll if followed by rolling (bound ±280)."""


@pytest.fixture(scope="module")
def root(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("limits") / "store"
    smoke_store(path)
    return path


def test_two_turns_warn_and_strict_stops(capsys: pytest.CaptureFixture[str]) -> None:
    robot = RobotModel(RobotConfig())
    for turns, warned in ((2.0, True), (0.5, False)):
        path = make_path(PathConfig(shape="helix", size=0.012, z=0.044, turns=turns,
                                    duration=60.0))
        theta0 = check_workspace(path, robot, 1.0)
        metrics = motor_limit_check(path, robot, theta0, TrackSettings())
        err = capsys.readouterr().err
        assert ("roll motor would pass 98%" in err) == warned
        assert (metrics["roll_needed_near_bound_s"] is not None) == warned
        assert (metrics["roll_needed_share_max"] >= 0.98) == warned
    with pytest.raises(UserError, match="run.motor_limit_strict"):
        motor_limit_check(make_path(PathConfig(shape="helix", turns=2.0)), robot, theta0,
                          TrackSettings(motor_limit_strict=True))
    assert motor_limit_check(path, robot, theta0, TrackSettings(motor_limit_share=0.0)) == {}


def test_strict_track_stores_nothing(root: Path) -> None:
    before = sorted((root / "runs").glob("*")) if (root / "runs").exists() else []
    result = himpc("track", *HELIX, "run.motor_limit_strict=true", f"paths.root={root}")
    assert result.exit_code == 2
    lines = [line for line in result.stderr.splitlines() if line.startswith("error:")]
    assert len(lines) == 1 and "roll motor" in lines[0] and "Traceback" not in result.stderr
    after = sorted((root / "runs").glob("*")) if (root / "runs").exists() else []
    assert after == before


@pytest.mark.slow
def test_bound_cost_keeps_a_two_turn_helix_within_bounds(root: Path) -> None:
    """Hi-MPC on the smoke model: with the bound cost (the default) the roll stays below
    98 % of its bound and no command is clamped; without it the roll runs into the bound."""
    shares = {}
    for label, extra in (("on", []), ("off", ["controller.secondary.weights.position_bound=[0]"])):
        result = himpc("track", *HELIX, *extra, f"paths.root={root}")
        assert result.exit_code == 0, result.stdout + result.stderr
        metrics = json.loads((root / "runs" / last_line(result) / "metrics.json").read_text())
        assert metrics["completed"]
        assert metrics["coverage_mean_mm"] > 0.0 and "coverage_dataset" in metrics
        shares[label] = np.asarray(metrics["theta_max"]) / np.asarray(metrics["position_bound"])
        if label == "on":
            assert shares[label].max() < 0.98
            assert metrics["clamped"] == 0
    assert shares["off"][0] > 0.99
