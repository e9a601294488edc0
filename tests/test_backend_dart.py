"""Checks of the DART backend against independent computations (fast: a few seconds)."""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np
import pytest

from himpc_cli.backends.base import Backend, CommandRejected, Observation
from himpc_cli.backends.config import DartBackendConfig, NoiseConfig
from himpc_cli.backends.dart import DartBackend
from himpc_cli.robot.config import RobotConfig
from himpc_cli.robot.model import RobotModel

PERIOD = 0.02
BENT = np.array([-0.25, 3.6, 0.4, 30.6, 4.2])  # tip near (15, 0, 45) mm
STRONGLY_BENT = np.array([0.0, 25.0, 20.0, 35.0, 20.0])


@pytest.fixture(scope="module")
def robot() -> RobotModel:
    return RobotModel(RobotConfig())


@pytest.fixture
def backend(robot: RobotModel) -> Iterator[DartBackend]:
    b = DartBackend(robot, DartBackendConfig(), NoiseConfig(), seed=7)
    yield b
    b.close()


def random_thetas(robot: RobotModel, n: int, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return rng.uniform(-1.0, 1.0, (n, robot.n_motors)) * robot.position_bounds


def move_to(backend: DartBackend, theta: np.ndarray, speed: float = 5.0) -> None:
    """Ramp the command linearly to ``theta`` at ``speed`` [rad/s] at most, then hold 0.5 s."""
    start = backend.command
    n = max(1, int(np.ceil(np.abs(theta - start).max() / (speed * PERIOD))))
    for a in np.linspace(0.0, 1.0, n + 1)[1:]:
        backend.step(start + a * (theta - start), PERIOD)
    for _ in range(25):
        backend.step(theta, PERIOD)


def moderate_motion(center: np.ndarray, seconds: float, speed: float = 5.0) -> np.ndarray:
    """Commands (N, 5): sinusoids of peak speed ``speed`` [rad/s] about ``center``."""
    omega = 2.0 * np.pi * 0.25
    phase = np.array([0.0, 0.7, 1.9, 2.6, 4.0])
    t = PERIOD * np.arange(1, int(seconds / PERIOD) + 1)[:, None]
    return center + speed / omega * (np.sin(omega * t + phase) - np.sin(phase))


# ----------------------------------------------------------------- kinematics and statics
def test_tip_matches_true_kinematics(robot: RobotModel, backend: DartBackend) -> None:
    for theta in random_thetas(robot, 50):
        column = theta.reshape(-1, 1)
        backend.skeleton.setPositions(robot.transmission.joint_positions(column).ravel())
        expected = robot.true.tip_position(column).ravel()
        np.testing.assert_allclose(backend.tip_position(), expected, rtol=0.0, atol=1e-12)


def hand_gravity_torques(robot: RobotModel, q: np.ndarray) -> np.ndarray:
    """g(q) [N·m] (7,) of M q̈ + C q̇ + g = τ, by hand: each link's weight at the middle of
    the segment it spans (base → joint 1, joint i → joint i+1, jaw joint → tip), moved to
    each joint through the true kinematics: g_i = −Σ_{b≥i} m_b (z_i × (c_b − o_i))·g."""
    rotations, origins, tip = robot.true.chain.joint_frames(q.reshape(-1, 1))
    points = [np.zeros(3)] + [o.ravel() for o in origins] + [tip.ravel()]
    # body 0 spans base → origin of joint frame 0; body i ≥ 1 spans origin i → origin i+1
    ends = [(points[0], points[1])] + [(points[i + 1], points[i + 2]) for i in range(1, 7)]
    coms = [0.5 * (a + b) for a, b in ends]
    masses = robot.cfg.link_masses
    gravity = np.asarray(robot.cfg.gravity, dtype=float)
    torques = np.zeros(7)
    for i in range(7):
        axis, origin = rotations[i][:, 2], origins[i].ravel()
        for b in range(i, 7):
            torques[i] -= masses[b] * np.cross(axis, coms[b] - origin) @ gravity
    return torques


def test_gravity_torques_match_hand_computation(robot: RobotModel, backend: DartBackend) -> None:
    skel = backend.skeleton
    for theta in random_thetas(robot, 30, seed=1):
        q = robot.transmission.joint_positions(theta.reshape(-1, 1)).ravel()
        skel.setPositions(q)
        skel.setVelocities(np.zeros(7))
        expected = hand_gravity_torques(robot, q)
        np.testing.assert_allclose(
            skel.getCoriolisAndGravityForces(),
            expected,
            rtol=1e-9,
            atol=1e-9 * np.abs(expected).max(),
        )


def test_servo_holding_torque_is_the_gravity_torque(
    robot: RobotModel, backend: DartBackend
) -> None:
    move_to(backend, STRONGLY_BENT)
    for _ in range(50):  # 1 s more: the servo settles in ~10 ms
        obs = backend.step(STRONGLY_BENT, PERIOD)
    q = backend.skeleton.getPositions()
    lmat = robot.transmission.jacobian(obs.theta.reshape(-1, 1))
    expected = lmat.T @ hand_gravity_torques(robot, q)
    assert np.abs(expected).max() > 0.5  # a bent pose with a clear gravity load
    np.testing.assert_allclose(obs.tau_true, expected, rtol=0.0, atol=1e-6)


# ----------------------------------------------------------------- dynamics
def test_step_satisfies_equations_of_motion(robot: RobotModel, backend: DartBackend) -> None:
    """One internal step obeys M(q_k) (q̇_{k+1} − q̇_k)/dt + h(q_k, q̇_k) = τ_servo − c q̇_{k+1}
    with the PD law evaluated at the end of the step (the documented implicit servo)."""
    rng = np.random.default_rng(3)
    skel, dt = backend.skeleton, backend.dt
    q0, v0 = rng.uniform(-0.5, 0.5, 7), rng.uniform(-1.0, 1.0, 7)
    q_ref, v_ref = rng.uniform(-0.5, 0.5, 7), rng.uniform(-1.0, 1.0, 7)
    skel.setPositions(q0)
    skel.setVelocities(v0)
    mass, bias = skel.getMassMatrix(), skel.getCoriolisAndGravityForces()
    skel.setForces(backend.kp * q_ref + backend.kd * v_ref)
    backend.world.step()
    q1, v1 = skel.getPositions(), skel.getVelocities()
    np.testing.assert_allclose(q1, q0 + dt * v1, rtol=0.0, atol=1e-14)
    servo = backend.kp * (q_ref - q1) + backend.kd * (v_ref - v1)
    rhs = servo - backend.joint_damping * v1
    np.testing.assert_allclose(
        mass @ (v1 - v0) / dt + bias, rhs, rtol=0.0, atol=1e-10 * np.abs(rhs).max()
    )


def passive_energy_error(robot_cfg: RobotConfig, time_step: float) -> float:
    """max |E(t) − E(0)| / max K(t) over a 1 s passive swing (no servo, no damping)."""
    cfg = DartBackendConfig(time_step=time_step, servo_stiffness=[0.0] * 7, servo_damping=[0.0] * 7)
    b = DartBackend(RobotModel(robot_cfg), cfg, NoiseConfig(), seed=0)
    skel = b.skeleton
    skel.setPositions(0.1 * np.array([0.0, 1.0, -1.0, 1.0, 1.0, -1.0, 1.0]))
    skel.setForces(np.zeros(7))
    e0 = skel.computePotentialEnergy()
    errors, kinetic = [], []
    for _ in range(int(round(1.0 / time_step))):
        b.world.step()
        kinetic.append(skel.computeKineticEnergy())
        errors.append(abs(kinetic[-1] + skel.computePotentialEnergy() - e0))
    b.close()
    return max(errors) / max(kinetic)


def test_passive_swing_conserves_energy() -> None:
    """Tolerance: 2 % of the peak kinetic energy over 1 s at dt = 0.1 ms, and the error is
    the integrator's (first order in dt: halving dt roughly halves it). At the default 1 ms
    the same swing drifts by ~9 %: the semi-implicit Euler is not symplectic on this chain,
    which does not matter for the heavily damped servoed robot."""
    cfg = RobotConfig(joint_damping=[0.0] * 7)
    fine = passive_energy_error(cfg, 1.0e-4)
    coarse = passive_energy_error(cfg, 2.0e-4)
    assert fine < 0.02
    assert coarse > 1.5 * fine


def test_damping_dissipates_energy(robot: RobotModel) -> None:
    cfg = DartBackendConfig(servo_stiffness=[0.0] * 7, servo_damping=[0.0] * 7)
    b = DartBackend(robot, cfg, NoiseConfig(), seed=0)
    skel = b.skeleton
    skel.setPositions(0.3 * np.array([0.0, 1.0, -1.0, 1.0, 1.0, -1.0, 1.0]))
    energy = [skel.computePotentialEnergy()]
    for _ in range(500):
        b.world.step()
        energy.append(skel.computeKineticEnergy() + skel.computePotentialEnergy())
    assert np.all(np.diff(energy) < 1e-9)


# ----------------------------------------------------------------- servo and torques
def test_servo_tracks_moderate_motion(robot: RobotModel, backend: DartBackend) -> None:
    """~5 rad/s motor speeds about a bent posture: joint errors < 1e-3 rad at every sample,
    motor torques clearly inside ±10 N·m yet well above the torque noise."""
    move_to(backend, BENT)
    errors, torques = [], []
    for theta in moderate_motion(BENT, 4.0):
        obs = backend.step(theta, PERIOD)
        q_cmd = robot.transmission.joint_positions(theta.reshape(-1, 1)).ravel()
        errors.append(np.abs(backend.skeleton.getPositions() - q_cmd).max())
        torques.append(obs.tau_true)
        assert np.abs(obs.theta - theta).max() < 0.05
    torques = np.abs(np.array(torques))
    assert max(errors) < 1e-3
    assert torques.max() < 5.0
    assert torques.max() > 0.5


def test_aggressive_motion_exceeds_torque_bounds(robot: RobotModel, backend: DartBackend) -> None:
    move_to(backend, BENT)
    theta, peak = BENT.copy(), np.zeros(robot.n_motors)
    for _ in range(10):  # elbow 1 at 95 rad/s for 0.2 s
        theta = theta.copy()
        theta[1] += 95.0 * PERIOD
        peak = np.maximum(peak, np.abs(backend.step(theta, PERIOD).tau_true))
    assert peak[1] > robot.torque_bounds[1]


# ----------------------------------------------------------------- measurement and noise
def test_noise_statistics_and_noiseless_truth(robot: RobotModel) -> None:
    noise = NoiseConfig(tip_position_std=1e-4, motor_torque_std=3e-2)
    b = DartBackend(robot, DartBackendConfig(), noise, seed=11)
    tip_err, tau_err = [], []
    for _ in range(1500):
        obs = b.step(np.zeros(robot.n_motors), PERIOD)
        tip_err.append(obs.tip - obs.tip_true)
        tau_err.append(obs.tau - obs.tau_true)
    np.testing.assert_allclose(obs.tip_true, b.tip_position(), rtol=0.0, atol=0.0)
    np.testing.assert_allclose(obs.tip_true, [0.0, 0.0, robot.true_lengths.sum()], atol=1e-12)
    tip_err, tau_err = np.array(tip_err), np.array(tau_err)
    assert abs(tip_err.std() / 1e-4 - 1.0) < 0.05
    assert abs(tau_err.std() / 3e-2 - 1.0) < 0.05
    assert np.abs(tip_err.mean(axis=0)).max() < 5 * 1e-4 / np.sqrt(1500)
    assert np.abs(tau_err.mean(axis=0)).max() < 5 * 3e-2 / np.sqrt(1500)

    quiet = DartBackend(robot, DartBackendConfig(), NoiseConfig(0.0, 0.0), seed=11)
    move_to(quiet, BENT)
    obs = quiet.observe()
    np.testing.assert_array_equal(obs.tip, obs.tip_true)
    np.testing.assert_array_equal(obs.tau, obs.tau_true)
    q = quiet.skeleton.getPositions().reshape(-1, 1)
    np.testing.assert_allclose(
        obs.tip_true, robot.true.chain.tip_position(q).ravel(), rtol=0.0, atol=1e-12
    )
    expected = robot.transmission.motor_torques(
        obs.theta.reshape(-1, 1), quiet.joint_servo_torques().reshape(-1, 1)
    )
    np.testing.assert_allclose(obs.tau_true, expected.ravel(), rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(
        obs.theta, robot.transmission.motor_positions(q).ravel(), rtol=0.0, atol=0.0
    )
    q_dot = quiet.skeleton.getVelocities().reshape(-1, 1)
    np.testing.assert_allclose(
        obs.theta_dot,
        robot.transmission.motor_velocities(obs.theta, q_dot).ravel(),
        rtol=1e-10,
        atol=1e-12,
    )
    with pytest.raises(ValueError):
        obs.theta[0] = 1.0  # observations are read-only


def test_same_seed_same_observations(robot: RobotModel) -> None:
    commands = moderate_motion(np.zeros(robot.n_motors), 1.0)
    runs = []
    for seed in (5, 5, 6):
        b = DartBackend(robot, DartBackendConfig(), NoiseConfig(), seed=seed)
        runs.append([b.step(theta, PERIOD) for theta in commands])
    for a, b in zip(runs[0], runs[1], strict=True):
        for field in ("time", "theta", "theta_dot", "tau", "tau_true", "tip", "tip_true"):
            np.testing.assert_array_equal(getattr(a, field), getattr(b, field))
    last_a, last_c = runs[0][-1], runs[2][-1]
    np.testing.assert_array_equal(last_a.tip_true, last_c.tip_true)
    assert not np.array_equal(last_a.tip, last_c.tip)


# ----------------------------------------------------------------- interface and safety
def test_implements_backend_interface(backend: DartBackend) -> None:
    assert isinstance(backend, Backend)
    assert backend.n_motors == 5
    assert isinstance(backend.observe(), Observation)


@pytest.mark.parametrize(
    ("motor", "value", "match"),
    [
        (0, 281.0, "motor 0 \\(roll\\).*281.*position bounds"),
        (2, -47.5, "motor 2 \\(elbow2\\).*-47.5.*position bounds"),
        (3, float("nan"), "motor 3 \\(pitch\\).*nan.*not finite"),
        (1, 3.0, "motor 1 \\(elbow1\\).*125 rad/s.*velocity bounds"),
    ],
)
def test_rejected_command_does_not_move(
    backend: DartBackend, motor: int, value: float, match: str
) -> None:
    before = backend.step(np.array([0.0, 0.5, 0.0, 0.0, 0.0]), PERIOD)
    q_before = backend.skeleton.getPositions()
    command = np.array([0.0, 0.5, 0.0, 0.0, 0.0])
    command[motor] = value
    with pytest.raises(CommandRejected, match=match):
        backend.step(command, PERIOD)
    assert backend.time == before.time
    assert backend.observe() is before
    np.testing.assert_array_equal(backend.skeleton.getPositions(), q_before)
    backend.step(np.array([0.0, 0.5, 0.0, 0.0, 0.0]), PERIOD)  # still usable


def test_bad_period_and_closed_backend(backend: DartBackend) -> None:
    with pytest.raises(ValueError, match="whole number"):
        backend.step(np.zeros(5), 0.0205)
    with pytest.raises(ValueError, match="positive"):
        backend.step(np.zeros(5), -0.02)
    backend.close()
    with pytest.raises(RuntimeError, match="closed"):
        backend.step(np.zeros(5), PERIOD)


def test_reset_returns_home(robot: RobotModel, backend: DartBackend) -> None:
    move_to(backend, BENT)
    assert backend.time > 0.0
    obs = backend.reset()
    assert obs.time == 0.0 and backend.time == 0.0
    np.testing.assert_array_equal(obs.theta, np.zeros(5))
    np.testing.assert_array_equal(obs.theta_dot, np.zeros(5))
    np.testing.assert_allclose(obs.tau_true, np.zeros(5), atol=1e-12)
    np.testing.assert_allclose(obs.tip_true, [0.0, 0.0, robot.true_lengths.sum()], atol=1e-12)
    # at rest: holding home for a period changes nothing (straight and hanging = equilibrium)
    again = backend.step(np.zeros(5), PERIOD)
    np.testing.assert_allclose(again.tip_true, obs.tip_true, atol=1e-12)
    assert again.time == pytest.approx(PERIOD)
