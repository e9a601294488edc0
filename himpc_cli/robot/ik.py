"""Position inverse kinematics of a redundant tool with a posture-optimal resolution.

Five motors place a 3-D tip position, leaving two redundant directions. Each target p is
solved as

    min_θ  h(θ) = ½ Σ_i w_i (θ_i / θ_M,i)²    s.t.  P(θ) = p,

first as the penalised least-squares problem min w_p²‖p − P(θ)‖² + 2h(θ) by
Levenberg-Marquardt (robust from any start, the singular straight posture included), then
closed exactly by Newton projections onto P(θ) = p along the h-weighted minimum-norm
direction. Each point is warm-started from the previous one, so a path is followed by one
continuous branch of solutions. The small roll weight lets the roll turn the bending plane.
Hand-written rather than an NLP solver call: a 5x5 solve per iteration is ~50x faster than
an IPOPT call per point, for the 11,500 points of a collection.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from himpc_cli.robot.model import MotorKinematics


class UnreachableTargetError(ValueError):
    """A target the approximate model cannot reach within the motor bounds."""


@dataclass
class IKSettings:
    """Solver settings of the posture-optimal inverse kinematics."""

    posture_weights: list[float] = field(default_factory=lambda: [0.01, 1.0, 1.0, 1.0, 1.0])
    """w_i of the posture cost, per motor of the full robot (inactive ones are ignored) [-]."""
    tolerance: float = 1e-9
    """Tip position residual accepted as solved [m]."""
    position_weight: float = 1e5
    """Weight of the tip residual against the posture cost in the LM phase [1/m]."""
    posture_tolerance: float = 1e-7
    """Largest relative motor change of an accepted iteration that counts as converged."""
    max_iterations: int = 50
    """Levenberg-Marquardt iterations per target."""
    max_step: float = 0.2
    """Largest step per iteration, as a fraction of each motor's bound [-]."""


class PostureIK:
    """Solves P(θ) = p point after point along a path (see module docstring)."""

    def __init__(self, kinematics: MotorKinematics, bounds: np.ndarray,
                 settings: IKSettings | None = None,
                 active_motors: list[int] | None = None) -> None:
        self.settings = settings or IKSettings()
        self.bounds = np.asarray(bounds, dtype=float)
        n = self.bounds.size
        active = list(range(n)) if active_motors is None else list(active_motors)
        if max(active) >= len(self.settings.posture_weights) or len(active) != n:
            raise ValueError("ik.posture_weights needs one weight per motor of the robot")
        weights = np.asarray([self.settings.posture_weights[i] for i in active], dtype=float)
        self.hessian = np.diag(weights / self.bounds**2)
        fk, jac = kinematics.casadi_functions
        self._fk = fk
        self._jac = jac

    def solve(self, target: np.ndarray, start: np.ndarray) -> tuple[np.ndarray, float]:
        """θ [rad] (n,) reaching ``target`` [m] (3,), and the residual norm [m].

        Levenberg-Marquardt on the stacked residual [w_p (p − P(θ)); H^½ θ] (robust from
        any start, the singular straight posture included), then Newton projections onto
        P(θ) = p along the H-weighted minimum-norm direction to close the last residual.
        Raises ``UnreachableTargetError`` if it does not converge within the motor bounds.
        """
        s = self.settings
        theta = np.asarray(start, dtype=float).copy()
        target = np.asarray(target, dtype=float).reshape(3)
        root_h = np.sqrt(np.diag(self.hessian))
        w_p = s.position_weight

        def cost(th: np.ndarray, err: np.ndarray) -> float:
            return float(w_p**2 * err @ err + (root_h * th) @ (root_h * th))

        error = target - self._tip(theta)
        current = cost(theta, error)
        damping = 1e-4
        for _ in range(s.max_iterations):
            jac = np.asarray(self._jac(theta))
            stacked = np.vstack([w_p * jac, np.diag(root_h)])
            resid = np.concatenate([w_p * error, -root_h * theta])
            normal = stacked.T @ stacked
            rhs = stacked.T @ resid
            accepted = False
            for _ in range(20):
                step = np.linalg.solve(normal + damping * np.diag(np.diag(normal)), rhs)
                candidate, cand_error = self._try(theta, step, target)
                cand_cost = cost(candidate, cand_error)
                if cand_cost < current:
                    accepted = True
                    damping = max(damping / 5.0, 1e-12)
                    break
                damping *= 10.0
            if not accepted:
                break
            moved = float(np.max(np.abs(candidate - theta) / self.bounds))
            theta, error, current = candidate, cand_error, cand_cost
            if moved < s.posture_tolerance:
                break
        h_inv = np.diag(1.0 / np.diag(self.hessian))
        for _ in range(5):
            jac = np.asarray(self._jac(theta))
            step = h_inv @ jac.T @ np.linalg.solve(jac @ h_inv @ jac.T, error)
            theta = theta + step
            error = target - self._tip(theta)
        residual = float(np.linalg.norm(error))
        if residual > s.tolerance or not np.all(np.isfinite(theta)):
            raise UnreachableTargetError(f"no IK solution (residual {residual * 1e3:.3g} mm)")
        if np.any(np.abs(theta) > self.bounds):
            i = int(np.argmax(np.abs(theta) / self.bounds))
            raise UnreachableTargetError(
                f"IK solution needs motor {i} at {theta[i]:.1f} rad beyond ±{self.bounds[i]:.0f} rad"
            )
        return theta, residual

    def _tip(self, theta: np.ndarray) -> np.ndarray:
        return np.asarray(self._fk(theta)).ravel()

    def _try(self, theta: np.ndarray, step: np.ndarray,
             target: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        scale = max(1.0, float(np.max(np.abs(step) / (self.settings.max_step * self.bounds))))
        candidate = theta + step / scale
        return candidate, target - self._tip(candidate)

    def solve_path(self, targets: np.ndarray, start: np.ndarray) -> np.ndarray:
        """θ along a path: targets (N, 3) [m] -> motor positions (N, n) [rad]."""
        out = np.empty((len(targets), np.asarray(start).size))
        theta = np.asarray(start, dtype=float)
        for i, target in enumerate(targets):
            try:
                theta, _ = self.solve(target, theta)
            except UnreachableTargetError as exc:
                point = np.round(np.asarray(target) * 1e3, 3).tolist()
                raise UnreachableTargetError(f"point {i} at {point} mm: {exc}") from None
            out[i] = theta
        return out
