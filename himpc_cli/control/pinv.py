"""Pseudo-inverse kinematic controller, the classical baseline (paper IV-B-3).

    θ̇ = J⁺(θ) (Ṗ_d(τ) + K (P_d(τ) − d̂ − P̃(θ))),   θ_cmd = θ + θ̇ Δt,   s = 1,

with J = ∂P̃/∂θ the Jacobian of the BNN-corrected kinematic model (CasADi derivative),
J⁺ the damped least-squares inverse Jᵀ(JJᵀ + λ²I)⁻¹ (``damping`` λ [m/rad]; λ = 0 is the
Moore-Penrose pseudo-inverse, the minimum-norm motor velocity), K a diagonal gain [1/s]
and d̂ the tip disturbance estimate of the observer (``feedback.py``; 0 without tip
feedback). Near a singular posture (the straight home posture) the plain pseudo-inverse
asks for speeds far beyond the bounds; the damping trades a small tracking bias in the
weakly controllable directions for bounded steps.

With ``clip`` (the default) the command is saturated like any classical controller's
output, with the MPCs' command filter (``filter_command``: the position bounds and the
velocity bounds relative to the previous command, shrunk by ``command_margin``), and
``clamped`` says when it changed the command; without it the raw command is sent and the
backend's check is the only safety layer. A non-finite velocity holds the previous
command (source ``hold``, with the reason).
"""

from __future__ import annotations

import time

import numpy as np

from himpc_cli.control.config import PinvConfig, diag_weight
from himpc_cli.control.feedback import TipDisturbanceObserver
from himpc_cli.control.himpc import ControlDecision, ControlState, filter_command
from himpc_cli.control.models import ControlModels
from himpc_cli.control.paths import PathProgress


class PinvController:
    """θ̇ = J⁺(Ṗ_d + K (P_d − d̂ − P̃)) at the measured θ (see module docstring)."""

    def __init__(
        self,
        models: ControlModels,
        cfg: PinvConfig | None = None,
        observer: TipDisturbanceObserver | None = None,
        command_margin: float = 1e-3,
    ) -> None:
        self.models = models
        self.cfg = cfg or PinvConfig()
        if not self.cfg.dt > 0.0 or self.cfg.damping < 0.0:
            raise ValueError("pinv dt must be > 0 and damping >= 0")
        if not 0.0 <= command_margin < 1.0:
            raise ValueError(f"command_margin must be in [0, 1), got {command_margin}")
        self.gain = diag_weight(self.cfg.gain, 3, "gain")
        self.dt = float(self.cfg.dt)
        self.observer = observer
        self.command_margin = float(command_margin)

    def reset(self) -> None:
        """Forget the disturbance estimate (the law itself is stateless)."""
        if self.observer is not None:
            self.observer.reset()

    def velocity(
        self, theta: np.ndarray, target: np.ndarray, target_velocity: np.ndarray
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
        extra: dict = {}
        aim = target
        if self.observer is not None:
            tip_model, tip_var = self.models.tip_numeric(theta)
            d_hat = self.observer.update(state.tip, tip_model, np.sqrt(tip_var))
            aim = target - d_hat
            extra["disturbance"] = d_hat
        theta_dot = self.velocity(theta, aim, progress.path.velocity(progress.tau))
        b = self.models.bounds
        if not np.all(np.isfinite(theta_dot)):
            return ControlDecision(
                theta_cmd=theta_prev.copy(),
                theta_dot_cmd=np.zeros_like(theta),
                s=1.0,
                source="hold",
                reason="non-finite command from the pseudo-inverse",
                reference=target,
                step_time=time.perf_counter() - start,
                **extra,
            )
        if self.cfg.clip:
            theta_cmd, clamped = filter_command(
                theta, theta_dot, self.dt, theta_prev, b.position, b.velocity, self.command_margin
            )
        else:
            theta_cmd, clamped = theta + theta_dot * self.dt, False
        applied = (theta_cmd - theta) / self.dt if clamped else theta_dot
        tip, var = self.models.tip_numeric(theta_cmd)
        tau, std = self.models.torque_numeric(theta, applied)
        elapsed = time.perf_counter() - start
        velocity_cmd = (theta_cmd - theta_prev) / self.dt
        return ControlDecision(
            theta_cmd=theta_cmd,
            theta_dot_cmd=velocity_cmd,
            s=1.0,
            source="pinv",
            clamped=clamped,
            reference=target,
            tip_pred=tip,
            tip_std=np.sqrt(var),
            torque_pred=tau,
            torque_std=std,
            primary_time=elapsed,
            step_time=elapsed,
            **extra,
        )
