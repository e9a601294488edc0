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
        path = make_path(PathConfig(shape="helix", size=0.012, z=0.044, turns=turns, duration=60.0))
        theta0 = check_workspace(path, robot, 1.0)
        metrics = motor_limit_check(path, robot, theta0, TrackSettings())
        err = capsys.readouterr().err
        assert ("roll motor would pass 98%" in err) == warned
        assert (metrics["roll_needed_near_bound_s"] is not None) == warned
        assert (metrics["roll_needed_share_max"] >= 0.98) == warned
    with pytest.raises(UserError, match="run.motor_limit_strict"):
        motor_limit_check(
            make_path(PathConfig(shape="helix", turns=2.0)),
            robot,
            theta0,
            TrackSettings(motor_limit_strict=True),
        )
    assert motor_limit_check(path, robot, theta0, TrackSettings(motor_limit_share=0.0)) == {}


def test_strict_track_stores_nothing(root: Path) -> None:
    before = sorted((root / "runs").glob("*")) if (root / "runs").exists() else []
    result = himpc("track", *HELIX, "run.motor_limit_strict=true", f"paths.root={root}")
    assert result.exit_code == 2
    lines = [line for line in result.stderr.splitlines() if line.startswith("error:")]
    assert len(lines) == 1 and "roll motor" in lines[0] and "Traceback" not in result.stderr
    after = sorted((root / "runs").glob("*")) if (root / "runs").exists() else []
    assert after == before


def test_bound_cost_is_zero_inside_the_band_and_one_at_the_bound() -> None:
    """The secondary's ``position_bound`` rows: √W_b · max(0, |θ|/θ_M − (1 − β)) / β per
    motor and stage; no rows at all with W_b = 0 (the paper's problem)."""
    import casadi as ca

    from himpc_cli.control.config import MPCConfig, MPCWeights, SolverConfig
    from himpc_cli.control.models import analytic_models
    from himpc_cli.control.secondary import SecondaryMPC

    models = analytic_models(RobotModel(RobotConfig()))
    sizes = {}
    for w in (0.0, 4.0):
        cfg = MPCConfig(
            horizon=2,
            weights=MPCWeights(position_bound=[w]),
            bound_band=0.2,
            solver=SolverConfig(max_iterations=5),
        )
        mpc = SecondaryMPC(models, cfg)
        sizes[w] = mpc.problem.r.numel()
        theta = ca.SX.sym("theta", mpc.n)
        rows = mpc._bound_residuals(theta)
        if w == 0.0:
            assert rows == []
            continue
        f = ca.Function("b", [theta], rows)
        bound = mpc.theta_max
        share = np.array([0.5, 0.8, 0.9, -1.0, 0.95])
        expected = 2.0 * np.maximum(0.0, np.abs(share) - 0.8) / 0.2
        np.testing.assert_allclose(np.asarray(f(share * bound)).ravel(), expected, atol=1e-12)
    assert sizes[4.0] == sizes[0.0] + 2 * models.n


@pytest.mark.slow
@pytest.mark.xfail(
    strict=True,
    reason="the bound cost breaks the torque bound on the smoke "
    "model (measured 18.2 N·m), so it is off by default",
)
def test_bound_cost_keeps_a_two_turn_helix_within_bounds(root: Path) -> None:
    """Hi-MPC on the smoke model: with the bound cost the roll stays below 98 % of its
    bound and no command is clamped; without it (the default) the roll runs into it.
    Strict xfail: on the smoke model the cost at 1e16 drove the pitch and yaw to their
    bounds and the true pitch torque to 18.2 N·m (bound 10), the path stalled."""
    shares = {}
    for label, extra in (
        ("on", ["controller.secondary.weights.position_bound=[1e16]"]),
        ("off", []),
    ):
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
