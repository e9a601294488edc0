"""Pseudo-inverse kinematic controller, the classical baseline (paper IV-B-3).

    θ̇ = J⁺(θ) (Ṗ_d(τ) + K (P_d(τ) − P̃(θ))),   θ_cmd = θ + θ̇ Δt,   s = 1,

with J = ∂P̃/∂θ the Jacobian of the BNN-corrected kinematic model (CasADi derivative),
J⁺ the Moore-Penrose pseudo-inverse (minimum-norm motor velocity; damped least squares
Jᵀ(JJᵀ + λ²I)⁻¹ when ``damping`` λ > 0) and K a diagonal gain [1/s]. No bounds are
imposed: the backend's own checks are the only safety layer.
"""

from __future__ import annotations

import time

import numpy as np

from himpc_cli.control.config import PinvConfig, diag_weight
from himpc_cli.control.himpc import ControlDecision, ControlState
from himpc_cli.control.models import ControlModels
from himpc_cli.control.paths import PathProgress


class PinvController:
    """θ̇ = J⁺(Ṗ_d + K (P_d − P̃)) at the measured θ (see module docstring)."""

    def __init__(self, models: ControlModels, cfg: PinvConfig | None = None) -> None:
        self.models = models
        self.cfg = cfg or PinvConfig()
        if not self.cfg.dt > 0.0 or self.cfg.damping < 0.0:
            raise ValueError("pinv dt must be > 0 and damping >= 0")
        self.gain = diag_weight(self.cfg.gain, 3, "gain")
        self.dt = float(self.cfg.dt)

    def reset(self) -> None:
        """Stateless; present for interface symmetry."""

    def velocity(self, theta: np.ndarray, target: np.ndarray, target_velocity: np.ndarray
                 ) -> np.ndarray:
        """θ̇ [rad/s] (n,) for a tip target [m] (3,) and its velocity [m/s] (3,)."""
        p, _, jac = self.models.tip(np.asarray(theta, float))
        p, jac = np.asarray(p).ravel(), np.asarray(jac)
        rhs = np.asarray(target_velocity, float) + self.gain * (np.asarray(target, float) - p)
        lam = self.cfg.damping
        if lam > 0.0:
            return jac.T @ np.linalg.solve(jac @ jac.T + lam**2 * np.eye(3), rhs)
        return np.linalg.pinv(jac) @ rhs

    def step(self, state: ControlState, progress: PathProgress) -> ControlDecision:
        """One control step at path time τ = progress.tau (the path advances with s = 1)."""
        start = time.perf_counter()
        theta = np.asarray(state.theta, float)
        theta_prev = theta if state.theta_cmd is None else np.asarray(state.theta_cmd, float)
        target = progress.path.position(progress.tau)
        theta_dot = self.velocity(theta, target, progress.path.velocity(progress.tau))
        theta_cmd = theta + theta_dot * self.dt
        tip, var = self.models.tip_numeric(theta_cmd)
        tau, std = self.models.torque_numeric(theta, theta_dot)
        elapsed = time.perf_counter() - start
        velocity_cmd = (theta_cmd - theta_prev) / self.dt
        return ControlDecision(theta_cmd=theta_cmd, theta_dot_cmd=velocity_cmd, s=1.0,
                               source="pinv", reference=target, tip_pred=tip,
                               tip_std=np.sqrt(var), torque_pred=tau, torque_std=std,
                               primary_status="pinv", primary_time=elapsed, step_time=elapsed)
