"""Learned-model reach along a path (``tracking/reach.py``)."""

from __future__ import annotations

import numpy as np

from himpc_cli.control import PathConfig, make_path
from himpc_cli.control.models import analytic_models
from himpc_cli.robot.config import RobotConfig
from himpc_cli.robot.model import RobotModel
from himpc_cli.tracking.reach import learned_reach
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
    # the same circle lifted above the tool's reach (its length is ~50 mm)
    high = make_path(PathConfig(shape="circle", size=0.010, z=0.060, duration=10.0))
    far = learned_reach(high, models, theta0, 1.0)
    assert far.first_beyond(1e-4) == 0.0
    gap, _ = far.worst()
    tips = np.linalg.norm(high.position(far.times), axis=1)
    assert 1e-3 < gap < float(np.max(tips))
