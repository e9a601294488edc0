"""Reference paths: time laws, shapes and the time dilation of the scaling factor."""

from __future__ import annotations

import numpy as np
import pytest

from himpc_cli.control import PATH_PRESETS, PathConfig, PathProgress, approach_commands, make_path


def test_circle_time_law_and_shape() -> None:
    path = make_path("circle")
    cfg = PATH_PRESETS["circle"]
    t = np.linspace(0.0, cfg.duration, 601)
    pos = path.position(t)
    radius = np.linalg.norm(pos[:, :2] - np.asarray(cfg.center), axis=1)
    np.testing.assert_allclose(radius, 0.015, atol=1e-12)
    np.testing.assert_allclose(pos[:, 2], 0.045)
    np.testing.assert_allclose(pos[0], [0.015, 0.0, 0.045], atol=1e-12)
    np.testing.assert_allclose(pos[-1], pos[0], atol=1e-12)  # one full lap
    np.testing.assert_allclose(path.velocity(0.0), 0.0)
    np.testing.assert_allclose(path.velocity(cfg.duration), 0.0)
    # quintic law: angle at mid-time is pi, velocity is the derivative of position
    np.testing.assert_allclose(path.position(30.0), [-0.015, 0.0, 0.045], atol=1e-12)
    h = 1e-5
    fd = (path.position(17.0 + h) - path.position(17.0 - h)) / (2 * h)
    np.testing.assert_allclose(path.velocity(17.0), fd, rtol=1e-6, atol=1e-12)


def test_square_corners_and_sides() -> None:
    path = make_path("square")
    assert path.cfg.start == "home"
    corners = path.position(np.array([0.0, 18.75, 37.5, 56.25, 75.0]))
    expected = np.array([[0.01, 0.01], [-0.01, 0.01], [-0.01, -0.01], [0.01, -0.01], [0.01, 0.01]])
    np.testing.assert_allclose(corners[:, :2], expected, atol=1e-12)
    np.testing.assert_allclose(corners[:, 2], 0.05)
    side = path.position(np.linspace(0.0, 18.75, 50))
    np.testing.assert_allclose(side[:, 1], 0.01, atol=1e-12)  # straight first side
    assert np.all(np.diff(side[:, 0]) <= 1e-15)
    np.testing.assert_allclose(path.velocity(np.array([0.0, 18.75, 37.5])), 0.0, atol=1e-12)


def test_full_speed_reproduces_path_time() -> None:
    path = make_path(PathConfig(duration=10.0))
    prog = PathProgress(path)
    while not prog.finished:
        prog.advance(1.0, 0.2)
        assert prog.tau == pytest.approx(min(prog.time, 10.0))
    assert prog.t_act == pytest.approx(10.0)


def test_scaling_stretches_time_not_shape() -> None:
    path = make_path(PathConfig(duration=10.0, size=0.01))
    prog = PathProgress(path)
    visited = []
    while not prog.finished:
        prog.advance(0.5, 0.2)
        visited.append(path.position(prog.tau))
    assert prog.t_act == pytest.approx(20.0)
    radius = np.linalg.norm(np.asarray(visited)[:, :2], axis=1)
    np.testing.assert_allclose(radius, 0.01, atol=1e-12)
    with pytest.raises(ValueError):
        prog.advance(1.5, 0.2)


def test_horizon_reference_is_time_dilated() -> None:
    path = make_path("circle")
    tau, dt, n = 12.3, 0.2, 10
    pd, dpd = path.horizon(tau, n, dt)
    k = np.arange(n)
    np.testing.assert_allclose(pd, path.position(tau + k * dt), atol=1e-15)
    np.testing.assert_allclose(pd + dpd, path.position(tau + (k + 1) * dt), atol=1e-15)
    s_pred = np.full(n - 1, 0.5)
    pd2, dpd2 = path.horizon(tau, n, dt, s_pred)
    np.testing.assert_allclose(pd2[0], pd[0])
    np.testing.assert_allclose(pd2[2], path.position(tau + 2 * 0.5 * dt), atol=1e-15)
    # s = 1 in the first stage gives the point the path advances to
    np.testing.assert_allclose(pd[0] + 1.0 * dpd[0], path.position(tau + dt), atol=1e-15)


def test_path_validation_and_approach() -> None:
    with pytest.raises(ValueError):
        make_path("triangle")
    with pytest.raises(ValueError):
        make_path(PathConfig(shape="hexagon"))
    start, goal = np.zeros(5), np.array([40.0, -3.0, -12.0, 35.0, -6.0])
    cmds = approach_commands(start, goal, 0.2, np.full(5, 100.0), 0.2)
    speeds = np.abs(np.diff(np.vstack([start, cmds]), axis=0)) / 0.2
    assert speeds.max() <= 20.0 + 1e-9
    np.testing.assert_allclose(cmds[-1], goal)
