"""Inverse kinematics along the paper's paths with the approximate model."""

from __future__ import annotations

import numpy as np
import pytest

from himpc_cli.robot.config import RobotConfig
from himpc_cli.robot.ik import PostureIK, UnreachableTargetError
from himpc_cli.robot.model import RobotModel


@pytest.fixture(scope="module")
def robot() -> RobotModel:
    return RobotModel(RobotConfig())


def circle(radius: float, z: float, z_amp: float = 0.0, n: int = 400) -> np.ndarray:
    phi = np.linspace(0.0, 2 * np.pi, n)
    return np.column_stack(
        [radius * np.cos(phi), radius * np.sin(phi), z + z_amp * np.sin(4 * phi)]
    )


def square(side: float, z: float, n_side: int = 100) -> np.ndarray:
    h = side / 2
    s = np.linspace(-h, h, n_side)
    pts = np.vstack(
        [
            np.column_stack([s, -h + 0 * s]),
            np.column_stack([h + 0 * s, s]),
            np.column_stack([-s, h + 0 * s]),
            np.column_stack([-h + 0 * s, -s]),
        ]
    )
    return np.column_stack([pts, np.full(len(pts), z)])


PATHS = {
    "training circle 13 mm": circle(0.013, 0.045, 0.003),
    "training circle 15 mm": circle(0.015, 0.045, 0.003),
    "training circle 17 mm": circle(0.017, 0.045, 0.003),
    "circle 15 mm at z 45": circle(0.015, 0.045),
    "square 20 mm at z 50": square(0.020, 0.050),
    "circle 10 mm at z 45": circle(0.010, 0.045),
}


@pytest.mark.parametrize("name", list(PATHS))
def test_paper_paths_are_reachable_within_bounds(robot: RobotModel, name: str) -> None:
    ik = PostureIK(robot.approx, robot.position_bounds)
    thetas = ik.solve_path(PATHS[name], np.zeros(robot.n_motors), far_start=True)
    tips = robot.approx.tip_positions(thetas)
    np.testing.assert_allclose(tips, PATHS[name], atol=1e-9)
    assert np.all(np.abs(thetas) < robot.position_bounds)
    if "circle" in name:  # a continuous branch: no jumps between neighbouring points
        assert np.max(np.abs(np.diff(thetas, axis=0)) / robot.position_bounds) < 0.05


def test_unreachable_target_names_the_point(robot: RobotModel) -> None:
    ik = PostureIK(robot.approx, robot.position_bounds)
    far = np.array([[0.015, 0.0, 0.045], [0.2, 0.0, 0.045]])
    with pytest.raises(UnreachableTargetError, match=r"point 1 at \[200.0, 0.0, 45.0\] mm"):
        ik.solve_path(far, np.zeros(robot.n_motors), far_start=True)


@pytest.mark.parametrize(
    "errors, low, high",
    [
        ([2e-3, 2e-3, 3e-3, 3e-3, 4e-3, 3e-3, 2.3e-3], 10e-3, 15e-3),  # micro_iges_positive
        ([2e-3, -2e-3, 3e-3, -3e-3, 4e-3, -3e-3, 2.3e-3], 2e-3, 4e-3),  # micro_iges (default)
    ],
)
def test_approximate_model_error_is_millimetre_scale(
    errors: list[float], low: float, high: float
) -> None:
    robot = RobotModel(RobotConfig(link_length_errors=errors))
    ik = PostureIK(robot.approx, robot.position_bounds)
    thetas = ik.solve_path(PATHS["training circle 15 mm"], np.zeros(robot.n_motors), far_start=True)
    err = np.linalg.norm(
        robot.true.tip_positions(thetas) - robot.approx.tip_positions(thetas), axis=1
    )
    assert low < err.mean() < high
