"""Learned-model reach along a path (``tracking/reach.py``)."""

from __future__ import annotations

import numpy as np

from himpc_cli.control import PathConfig, make_path
from himpc_cli.control.models import analytic_models
from himpc_cli.robot.config import RobotConfig
from himpc_cli.robot.model import RobotModel
from himpc_cli.tracking.reach import learned_reach, true_reach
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
    square = make_path(PathConfig(shape="square", size=0.020, z=0.050, duration=20.0,
                                  start="home"))
    robot = RobotModel(RobotConfig())
    theta0 = check_workspace(square, robot, 1.0)
    assert true_reach(square, robot.true, robot.position_bounds, theta0, 1.0).worst()[0] < 1e-7
    short = RobotModel(RobotConfig(link_lengths=[0.003, 0.008, 0.010, 0.008, 0.010, 0.006,
                                                 0.005]))
    report = true_reach(square, short.true, short.position_bounds,
                        check_workspace(square, short, 1.0), 1.0)
    # every corner and side is above that tool's highest tip (z ≤ 48.9 mm there)
    assert report.first_beyond(1e-4) == 0.0
    assert 1e-3 < report.worst()[0] < 5e-3
