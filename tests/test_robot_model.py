"""Parity and consistency checks of the robot model (transmission and kinematics)."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from himpc_cli.robot.config import RobotConfig
from himpc_cli.robot.mathops import CASADI
from himpc_cli.robot.model import RobotModel


@pytest.fixture(scope="module")
def robot() -> RobotModel:
    return RobotModel(RobotConfig())


def random_thetas(robot: RobotModel, n: int, seed: int = 0, fraction: float = 0.9) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return rng.uniform(-1.0, 1.0, (n, robot.n_motors)) * robot.position_bounds * fraction


def test_transmission_defined_over_the_whole_motor_box(robot: RobotModel) -> None:
    assert robot.transmission.max_sine_over_bounds(robot.position_bounds) < 1.0


def test_mapping_round_trip(robot: RobotModel) -> None:
    for theta in random_thetas(robot, 50):
        q = robot.transmission.joint_positions(theta.reshape(-1, 1))
        back = robot.transmission.motor_positions(q)
        np.testing.assert_allclose(back.ravel(), theta, atol=1e-10)


def test_mapping_is_nonlinear_and_coupled(robot: RobotModel) -> None:
    tr = robot.transmission
    elbow = np.zeros((5, 1))
    elbow[1] = 50.0
    q_full = tr.joint_positions(elbow).ravel()
    q_half = tr.joint_positions(elbow / 2).ravel()
    assert abs(q_full[1] - 2 * q_half[1]) > 1e-3  # nonlinear in the motor angle
    assert abs(q_full[3]) > 1e-3  # the elbow-2 tendons cross elbow 1: coupling
    assert q_full[2] == pytest.approx(q_full[1], rel=0.2)  # 1:2 capstans bend both joints


def test_transmission_jacobian_matches_finite_differences(robot: RobotModel) -> None:
    tr = robot.transmission
    eps = 1e-5
    for theta in random_thetas(robot, 10, seed=1):
        col = theta.reshape(-1, 1)
        lmat = tr.jacobian(col)
        fd = np.zeros_like(lmat)
        for j in range(robot.n_motors):
            d = np.zeros_like(col)
            d[j] = eps
            diff = tr.joint_positions(col + d) - tr.joint_positions(col - d)
            fd[:, j] = (diff / (2 * eps)).ravel()
        np.testing.assert_allclose(lmat, fd, rtol=1e-6, atol=1e-12)


def test_motor_torques_are_l_transpose_joint_torques(robot: RobotModel) -> None:
    theta = random_thetas(robot, 1, seed=2)[0].reshape(-1, 1)
    tau_j = np.arange(1.0, 8.0).reshape(-1, 1)
    tau_m = robot.transmission.motor_torques(theta, tau_j)
    np.testing.assert_allclose(tau_m, robot.transmission.jacobian(theta).T @ tau_j)
    # Virtual work: τ_motᵀ δθ = τ_jᵀ δq for a small motion.
    dtheta = 1e-6 * np.ones_like(theta)
    tr = robot.transmission
    dq = tr.joint_positions(theta + dtheta) - tr.joint_positions(theta)
    assert (tau_m.T @ dtheta).item() == pytest.approx((tau_j.T @ dq).item(), rel=1e-4)


@pytest.mark.parametrize("which", ["approx", "true"])
def test_numpy_and_casadi_kinematics_agree(robot: RobotModel, which: str) -> None:
    kin = getattr(robot, which)
    sym = ca.SX.sym("theta", robot.n_motors)
    fk = ca.Function("fk", [sym], [kin.tip_position(sym, CASADI)])
    jac = ca.Function("tip_jac", [sym], [kin.jacobian(sym, CASADI)])
    for theta in random_thetas(robot, 25, seed=3):
        col = theta.reshape(-1, 1)
        np.testing.assert_allclose(np.asarray(fk(col)), kin.tip_position(col), rtol=0, atol=1e-12)
        np.testing.assert_allclose(np.asarray(jac(col)), kin.jacobian(col), rtol=0, atol=1e-12)


def test_motor_jacobian_matches_casadi_ad_and_finite_differences(robot: RobotModel) -> None:
    sym = ca.SX.sym("theta", robot.n_motors)
    ad = ca.Function("ad", [sym], [ca.jacobian(robot.approx.tip_position(sym, CASADI), sym)])
    eps = 1e-4
    for theta in random_thetas(robot, 10, seed=4):
        col = theta.reshape(-1, 1)
        jac = robot.approx.jacobian(col)
        np.testing.assert_allclose(np.asarray(ad(col)), jac, rtol=1e-9, atol=1e-15)
        fd = np.zeros_like(jac)
        for j in range(robot.n_motors):
            d = np.zeros_like(col)
            d[j] = eps
            fd[:, j] = (
                (robot.approx.tip_position(col + d) - robot.approx.tip_position(col - d))
                / (2 * eps)
            ).ravel()
        np.testing.assert_allclose(jac, fd, rtol=1e-5, atol=1e-12)


def test_home_is_straight_and_models_differ_by_the_length_errors(robot: RobotModel) -> None:
    home = np.zeros((robot.n_motors, 1))
    cfg = robot.cfg
    np.testing.assert_allclose(
        robot.true.tip_position(home).ravel(), [0, 0, sum(cfg.link_lengths)], atol=1e-15
    )
    np.testing.assert_allclose(
        robot.approx.tip_position(home).ravel(),
        [0, 0, sum(cfg.link_lengths) + sum(cfg.link_length_errors)],
        atol=1e-15,
    )


def test_batched_tip_positions(robot: RobotModel) -> None:
    thetas = random_thetas(robot, 7, seed=5)
    batched = robot.approx.tip_positions(thetas)
    single = np.array([robot.approx.tip_position(t.reshape(-1, 1)).ravel() for t in thetas])
    np.testing.assert_allclose(batched, single, atol=1e-15)


def test_real_robot_variant_fixes_the_roll() -> None:
    cfg = RobotConfig(active_motors=[1, 2, 3, 4])
    robot = RobotModel(cfg)
    assert robot.n_motors == 4
    theta = np.array([[10.0], [5.0], [-20.0], [30.0]])
    q = robot.transmission.joint_positions(theta)
    assert q[0, 0] == 0.0
    full = RobotModel(RobotConfig()).transmission.joint_positions(np.vstack([[0.0], theta]))
    np.testing.assert_allclose(q, full)
