"""Learned-model reach along a path (``tracking/reach.py``)."""

from __future__ import annotations

import numpy as np
import pytest

from himpc_cli.control import PathConfig, make_path
from himpc_cli.control.models import analytic_models
from himpc_cli.robot.config import RobotConfig
from himpc_cli.robot.model import RobotModel
from himpc_cli.tracking.reach import learned_reach, roll_along, true_reach
from himpc_cli.tracking.setup import check_workspace


def test_reach_is_zero_on_a_reachable_path_and_found_beyond_it() -> None:
    robot = RobotModel(RobotConfig())
    models = analytic_models(robot)
    path = make_path(PathConfig(shape="circle", size=0.010, z=0.040, duration=10.0))
    theta0 = check_workspace(path, robot, 1.0)
    report = learned_reach(path, models, theta0, 1.0)
    assert report.times.size == 11
    assert report.worst()[0] < 1e-7
    assert report.first_beyond(1e-4) is None
    # the same circle lifted above the tool's reach (its length is 56 mm)
    high = make_path(PathConfig(shape="circle", size=0.010, z=0.060, duration=10.0))
    far = learned_reach(high, models, theta0, 1.0)
    assert far.first_beyond(1e-4) == 0.0
    gap, _ = far.worst()
    tips = np.linalg.norm(high.position(far.times), axis=1)
    assert 1e-3 < gap < float(np.max(tips))


def test_the_papers_square_is_within_the_true_tools_reach_and_not_a_50_mm_tools() -> None:
    # paper IV-A-2: 20 mm square at z = 50 mm, started from the straight home posture
    square = make_path(PathConfig(shape="square", size=0.020, z=0.050, duration=20.0, start="home"))
    robot = RobotModel(RobotConfig())
    theta0 = check_workspace(square, robot, 1.0)
    assert true_reach(square, robot.true, robot.position_bounds, theta0, 1.0).worst()[0] < 1e-7
    short = RobotModel(RobotConfig(link_lengths=[0.003, 0.008, 0.010, 0.008, 0.010, 0.006, 0.005]))
    report = true_reach(
        square, short.true, short.position_bounds, check_workspace(square, short, 1.0), 1.0
    )
    # every corner and side is above that tool's highest tip (z ≤ 48.9 mm there)
    assert report.first_beyond(1e-4) == 0.0
    assert 1e-3 < report.worst()[0] < 5e-3


def _data_stats(models, mean: list[float]):
    """``models`` with a kinematic group whose training inputs had this mean posture."""
    from dataclasses import replace

    models.kin = replace(
        models.kin, input_mean=np.asarray(mean, float), input_std=np.ones(len(mean))
    )
    return models


def test_home_posture_rolls_the_straight_tool_so_the_datas_bend_points_at_the_path() -> None:
    """``run.home_roll=data``: only the roll moves (the straight tool's tip stays where it
    is), and from there the bend the data lean on most, moved in its data sign, moves the
    tip towards the path's first point; data bent the other way give the other branch,
    half a joint revolution away; ``zero`` is θ = 0."""
    from himpc_cli.tracking.setup import home_posture

    robot = RobotModel(RobotConfig())
    square = make_path(PathConfig(shape="square", size=0.020, z=0.050, duration=75.0, start="home"))
    fk, _ = robot.approx.casadi_functions
    home_tip = np.asarray(fk(np.zeros(5))).ravel()
    goal = square.position(0.0) - home_tip
    rolls = []
    for sign in (1.0, -1.0):  # the data's pitch bend at +46 rad, then at -46 rad
        models = _data_stats(analytic_models(robot), [136.0, -3.8, -14.9, sign * 46.3, -7.1])
        theta = home_posture(square, robot, models, "data")
        assert np.all(theta[1:] == 0.0) and theta[0] != 0.0
        np.testing.assert_allclose(np.asarray(fk(theta)).ravel(), home_tip, atol=1e-12)
        bent = theta.copy()
        bent[3] = 0.01 * sign
        move = np.asarray(fk(bent)).ravel() - home_tip
        cos = move[:2] @ goal[:2] / (np.linalg.norm(move[:2]) * np.linalg.norm(goal[:2]))
        assert cos > np.cos(np.radians(0.5))
        rolls.append(theta[0])
    assert abs(rolls[0] - rolls[1]) > 10.0, rolls  # a different branch, not a nudge
    assert np.all(home_posture(square, robot, models, "zero") == 0.0)


def _turns_csv(folder, turns: float, radius: float = 0.012, z: float = 0.045):
    """A waypoints CSV circling the shaft axis ``turns`` times (t [s], x, y, z [m])."""
    phase = np.linspace(0.0, 2.0 * np.pi * turns, int(80 * turns) + 1)
    rows = "\n".join(
        f"{10.0 * p / (2 * np.pi):.6f},{radius * np.cos(p):.6f},{radius * np.sin(p):.6f},{z:.6f}"
        for p in phase
    )
    path = folder / f"turns{turns:g}.csv"
    path.write_text("t,x,y,z\n" + rows + "\n")
    return str(path)


def test_roll_check_finds_the_bound_of_a_two_turn_path(tmp_path) -> None:
    """Two shaft turns need 2 × 188.5 rad of roll (gear 30), beyond its ±280 rad: the
    roll estimate reaches the bound within the second turn; one turn stays clear."""
    robot = RobotModel(RobotConfig())
    shares = {}
    for turns in (1.0, 2.0):
        path = make_path(
            PathConfig(shape="waypoints", file=_turns_csv(tmp_path, turns), duration=30.0 * turns)
        )
        theta0 = check_workspace(path, robot, 0.5)
        report = roll_along(path, robot, theta0)
        assert report is not None
        span = report.roll.max() - report.roll.min()
        assert span == pytest.approx(
            turns * 2 * np.pi * robot.cfg.transmission.roll_gear_ratio, rel=1e-3
        )
        shares[turns] = report.share_max()
        hit = report.first_near_bound(0.98)
        assert (hit is None) == (turns == 1.0)
        if hit is not None:
            assert 30.0 < hit < path.duration  # within the second turn
    assert shares[2.0] >= 1.0 > 0.98 > shares[1.0]
    fixed = RobotModel(RobotConfig(active_motors=[1, 2, 3, 4]))
    assert "roll" in fixed.motor_names or roll_along(path, fixed, theta0[1:]) is None


def test_home_positioning_takes_the_datas_branch_and_leaves_the_roll_room_for_the_path() -> None:
    """``run.home_branch=data``: the posture a home-started run is positioned at has the
    learned tip on P_d(0), the bend signs of the data's nearest posture (whichever they
    are), and, where that posture's roll leaves no room for the path's turn about the
    shaft, the same bends one shaft turn of the roll lower."""
    from himpc_cli.tracking.config import TrackSettings
    from himpc_cli.tracking.prerun import posture_in_data_family

    robot = RobotModel(RobotConfig())
    models = analytic_models(robot)
    settings = TrackSettings()
    fk, _ = robot.approx.casadi_functions
    circle = make_path(PathConfig(shape="circle", size=0.010, z=0.045, duration=30.0, start="home"))
    goal = circle.position(0.0)
    reach = check_workspace(circle, robot, 1.0)  # the approximate IK of P_d(0)
    period = roll_along(circle, robot, reach).period
    for bends in (reach[1:], -reach[1:]):  # a posture family and its mirror
        # data: the tool rolled through two turns with these bends, scaled by 0.9-1.1
        grid = np.linspace(-250.0, 250.0, 2001)
        postures = np.vstack(
            [
                np.column_stack([grid, np.tile(np.multiply(bends, k), (grid.size, 1))])
                for k in (0.9, 1.0, 1.1)
            ]
        )
        rolls = postures[:, 0]
        tips = robot.approx.tip_positions(postures)
        low = posture_in_data_family(
            postures[rolls < 0], tips[rolls < 0], circle, robot, models, settings
        )
        np.testing.assert_allclose(models.tip_numeric(low)[0], goal, atol=1e-6)
        assert np.all(np.sign(low[1:]) == np.sign(bends))
        report = roll_along(circle, robot, low)
        assert report.first_near_bound(settings.motor_limit_share) is None
        # only postures whose roll a further turn would drive past the bound: shifted
        high_rows = rolls > 280.0 * 0.98 - period + 1.0
        high = posture_in_data_family(
            postures[high_rows], tips[high_rows], circle, robot, models, settings
        )
        assert np.all(np.sign(high[1:]) == np.sign(bends))
        assert high[0] < postures[high_rows][:, 0].min()  # below the data's rolls
        assert roll_along(circle, robot, high).first_near_bound(0.98) is None
        np.testing.assert_allclose(np.asarray(fk(high)).ravel(), goal, atol=5e-4)
