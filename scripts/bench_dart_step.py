"""Benchmark of the DART backend: µs per internal step and per 20 ms control period.

Runs the default robot through a moderate motor-space motion (every motor moving at up to
~5 rad/s around a bent posture, like the data collection) with ``DartBackend.step``, and
the same motion with a naive baseline that recomputes θ_ref(t), q(θ_ref) and L(θ_ref)
through the transmission at every internal step, reads the state and computes the servo
torque every step (for a period average), and steps the world with collision detection
of the (shape-less) skeleton left on. Prints both and their ratio.

    PYTHONPATH=. python scripts/bench_dart_step.py [--periods 2000]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from himpc_cli.backends.config import DartBackendConfig, NoiseConfig
from himpc_cli.backends.dart import DartBackend
from himpc_cli.robot.config import RobotConfig
from himpc_cli.robot.model import RobotModel

PERIOD = 0.02


def motion(n_periods: int, robot: RobotModel) -> np.ndarray:
    """Motor commands (n_periods, n): a bent posture plus sinusoids of peak speed 5 rad/s,
    reached by a 2 s linear ramp from home."""
    center = np.array([-0.25, 3.6, 0.4, 30.6, 4.2])[: robot.n_motors]
    omega = 2.0 * np.pi * 0.25
    amplitude = 5.0 / omega
    phase = np.linspace(0.0, 4.0, robot.n_motors)
    t = PERIOD * np.arange(1, n_periods + 1)[:, None]
    wave = center + amplitude * (np.sin(omega * t + phase) - np.sin(phase))
    ramp = np.clip(t / 2.0, 0.0, 1.0)
    return ramp * wave


def naive_period(
    backend: DartBackend, theta_prev: np.ndarray, theta_cmd: np.ndarray, period: float
) -> np.ndarray:
    """One control period, done the naive way; returns the period-averaged joint torque."""
    trans, skel, world = backend.transmission, backend.skeleton, backend.world
    n_steps = int(round(period / backend.dt))
    theta_dot = (theta_cmd - theta_prev) / period
    total = np.zeros(7)
    for k in range(1, n_steps + 1):
        theta_ref = (theta_prev + (k / n_steps) * (theta_cmd - theta_prev)).reshape(-1, 1)
        q_ref = trans.joint_positions(theta_ref).ravel()
        q_dot_ref = (trans.jacobian(theta_ref) @ theta_dot.reshape(-1, 1)).ravel()
        skel.setForces(backend.kp * q_ref + backend.kd * q_dot_ref)
        world.step()
        q, q_dot = skel.getPositions(), skel.getVelocities()
        total += backend.kp * (q_ref - q) + backend.kd * (q_dot_ref - q_dot)
    backend.world.checkCollision()
    return total / n_steps


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--periods", type=int, default=2000, help="control periods to run")
    args = parser.parse_args()
    robot = RobotModel(RobotConfig())
    commands = motion(args.periods, robot)
    steps_per_period = int(round(PERIOD / DartBackendConfig().time_step))
    n_steps = args.periods * steps_per_period

    backend = DartBackend(robot, DartBackendConfig(), NoiseConfig(), seed=0)
    start = time.perf_counter()
    for theta in commands:
        backend.step(theta, PERIOD)
    fast = time.perf_counter() - start

    start = time.perf_counter()
    for _ in range(n_steps):
        backend.world.step()
    bare = time.perf_counter() - start

    baseline = DartBackend(robot, DartBackendConfig(), NoiseConfig(), seed=0)
    prev = np.zeros(robot.n_motors)
    start = time.perf_counter()
    for theta in commands:
        naive_period(baseline, prev, theta, PERIOD)
        baseline._measure()  # same per-period observation work as the backend
        prev = theta
    naive = time.perf_counter() - start

    print(
        f"{args.periods} periods of {PERIOD * 1e3:.0f} ms = {n_steps} internal steps "
        f"of {backend.dt * 1e3:g} ms"
    )
    print(
        f"DartBackend.step : {fast / n_steps * 1e6:7.1f} µs/step, "
        f"{fast / args.periods * 1e3:6.3f} ms/period"
    )
    print(f"bare world.step  : {bare / n_steps * 1e6:7.1f} µs/step (DART alone)")
    print(
        f"naive baseline   : {naive / n_steps * 1e6:7.1f} µs/step, "
        f"{naive / args.periods * 1e3:6.3f} ms/period"
    )
    print(f"speed-up vs naive: {naive / fast:.1f}x")
    print(f"11,500 samples at this speed: {fast / args.periods * 11500:.1f} s")


if __name__ == "__main__":
    main()
