"""Reach of the learned model (and, in simulation, of the true tool) along a path,
checked before a run.

``check_workspace`` (setup.py) asks whether the APPROXIMATE model reaches each path point;
the MPCs plan with the BNN-corrected model P̃ = P_app + P_err, which can reach less (off
its data, P_err bends the workspace). Where P̃ cannot reach the reference, the primary MPC
slows the path down (s → 0) and the run stalls, e.g. a square at a height a short tool
reaches only near its bound: P̃ then misses the reference from the posture branch the
run follows and both MPCs stop short of the corner. Where the true tool cannot reach the
path at all (``true_reach``) no controller can track it, which the simulation knows and
a hardware run does not.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from himpc_cli.control.models import ControlModels
from himpc_cli.control.paths import ReferencePath
from himpc_cli.robot.model import MotorKinematics, RobotModel

TipJacobian = Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]]
"""θ (n,) [rad] -> (tip position (3,) [m], its motor Jacobian (3, n) [m/rad])."""


@dataclass
class ReachReport:
    """A tip model's reach along a path."""

    times: np.ndarray
    """Path times checked τ (K,) [s]."""
    gaps: np.ndarray
    """min_θ |P̃(θ) − P_d(τ)| near the previous point's posture (K,) [m]."""

    def worst(self) -> tuple[float, float]:
        """(largest gap [m], its path time [s])."""
        i = int(np.argmax(self.gaps))
        return float(self.gaps[i]), float(self.times[i])

    def first_beyond(self, tolerance: float) -> float | None:
        """The first path time whose gap exceeds ``tolerance`` [m], None if none does."""
        over = np.flatnonzero(self.gaps > tolerance)
        return float(self.times[over[0]]) if over.size else None


def learned_reach(
    path: ReferencePath, models: ControlModels, theta_start: np.ndarray, step: float
) -> ReachReport:
    """``reach_along`` of P̃ (the BNN-corrected tip the MPCs plan with)."""
    tip_map = models.tip_jacobian_map(1)
    return reach_along(
        path,
        lambda theta: tuple(a.copy() for a in tip_map(theta)),
        models.bounds.position,
        theta_start,
        step,
    )


def true_reach(
    path: ReferencePath,
    kinematics: MotorKinematics,
    bound: np.ndarray,
    theta_start: np.ndarray,
    step: float,
) -> ReachReport:
    """``reach_along`` of a known tool (the simulated robot's true kinematics)."""
    fk, jac = kinematics.casadi_functions
    return reach_along(
        path,
        lambda theta: (np.asarray(fk(theta)).ravel(), np.asarray(jac(theta))),
        bound,
        theta_start,
        step,
    )


def reach_along(
    path: ReferencePath,
    tip_jacobian: TipJacobian,
    bound: np.ndarray,
    theta_start: np.ndarray,
    step: float,
    iterations: int = 300,
) -> ReachReport:
    """Damped least squares on a tip model (Levenberg-Marquardt, θ held in the motor
    position bounds ``bound`` (n,) [rad]) at P_d(τ) every ``step`` s of path time, each from
    the previous point's posture (the branch a tracking controller follows), from
    ``theta_start`` (n,) [rad].

    Hand-written rather than an NLP solver per point: 150 points of a 5-DOF tip model
    take ~0.5 s this way (sequential, warm-started, one Jacobian evaluation a step; near a
    motor bound, where the clipped steps are short, a point can take a few hundred)."""
    times = np.array([*np.arange(0.0, path.duration, step), path.duration])
    targets = path.position(times)
    tip_map = tip_jacobian
    theta = np.asarray(theta_start, float).copy()
    gaps = np.empty(times.size)
    for i, target in enumerate(targets):
        damping = 1e-6
        tip, jac = tip_map(theta)
        err = tip - target
        for _ in range(iterations):
            if float(np.linalg.norm(err)) < 1e-9:
                break
            hess = jac.T @ jac
            # Marquardt's diagonal damping: the roll's motor angle moves the tip ~30x less
            # per radian than the others, and an identity damping stalls it
            scale = np.diag(hess) + 1e-12 * (np.trace(hess) + 1e-30)
            trial = np.clip(
                theta - np.linalg.solve(hess + damping * np.diag(scale), jac.T @ err), -bound, bound
            )
            tip_t, jac_t = tip_map(trial)
            if np.linalg.norm(tip_t - target) < np.linalg.norm(err):
                theta, err, jac = trial, tip_t - target, jac_t
                damping = max(damping / 10.0, 1e-9)
            else:
                damping *= 10.0
                if damping > 1e6:
                    break
        gaps[i] = float(np.linalg.norm(err))
    return ReachReport(times, gaps)


@dataclass
class RollReport:
    """The roll motor's position a path needs when the tool follows its circling about
    the shaft axis by rolling (as the MPCs do; the only other way round is to bend the
    tool through the axis)."""

    times: np.ndarray
    """Path times τ (K,) [s]."""
    roll: np.ndarray
    """Roll motor position θ_roll(τ) = θ_roll,start + Δφ(τ) / k (K,) [rad]: Δφ the
    unwrapped angle of P_d(τ) about the shaft axis since τ = 0, k = ∂φ_tip/∂θ_roll the
    tip's turn per roll motor radian (1 / gear ratio, signed)."""
    bound: float
    """The roll motor's position bound θ_M [rad]."""
    motor: int = 0
    """Index of the roll among the motors [-]."""
    period: float = 0.0
    """Roll motor travel of one turn of the tool about the shaft, 2π / |k| [rad]."""

    def share_max(self) -> float:
        """max |θ_roll| / θ_M along the path [-]."""
        return float(np.max(np.abs(self.roll)) / self.bound)

    def first_near_bound(self, share: float) -> float | None:
        """The first path time [s] where |θ_roll| reaches ``share`` of θ_M, None if never."""
        over = np.flatnonzero(np.abs(self.roll) >= share * self.bound)
        return float(self.times[over[0]]) if over.size else None


def roll_along(
    path: ReferencePath, robot: RobotModel, theta_start: np.ndarray, n_points: int = 4000
) -> RollReport | None:
    """``RollReport`` of ``path`` from ``theta_start`` (n,) [rad] on a fine grid of
    ``n_points`` path times (fine enough to unwrap the angle); None for a robot whose roll
    is not an active motor or whose start tip lies on the axis. k comes from the
    approximate model at the start posture (the roll turns the whole tool about the axis,
    so k does not depend on the posture)."""
    names = list(robot.motor_names)
    if "roll" not in names:
        return None
    i = names.index("roll")
    fk = robot.approx.casadi_functions[0]

    def azimuth(theta: np.ndarray) -> float:
        tip = np.asarray(fk(theta)).ravel()
        return float(np.arctan2(tip[1], tip[0]))

    nudge = np.zeros(robot.n_motors)
    nudge[i] = 1e-3 * robot.position_bounds[i]
    turned = float(np.angle(np.exp(1j * (azimuth(theta_start + nudge) - azimuth(theta_start)))))
    if turned == 0.0:
        return None
    times = np.linspace(0.0, path.duration, n_points)
    xy = path.position(times)[:, :2]
    phase = np.unwrap(np.arctan2(xy[:, 1], xy[:, 0]))
    roll = theta_start[i] + (phase - phase[0]) * nudge[i] / turned
    return RollReport(
        times, roll, float(robot.position_bounds[i]), i, float(abs(2.0 * np.pi * nudge[i] / turned))
    )
