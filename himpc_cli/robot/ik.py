"""Position inverse kinematics of a redundant tool with a posture-optimal resolution.

Five motors place a 3-D tip position, leaving two redundant directions. Each target p is
solved as

    min_θ  h(θ) = ½ Σ_i w_i (θ_i / θ_M,i)²    s.t.  P(θ) = p,

(plus a cubic barrier beyond ``barrier_start`` of each bound; with ``axes`` only those tip
coordinates are imposed, e.g. x and y of the real robot's collection, z left free) by
Newton's method on its
KKT conditions ∇h + Jᵀλ = 0, P(θ) = p, with the exact Hessian of
the Lagrangian from CasADi (one SX Function call per iteration), warm-started from the
previous point of a path so that the path is followed by one continuous branch of local
minimisers. Where Newton does not converge (the first point, started at the singular
straight posture), a Levenberg-Marquardt phase on  w_p²‖p − P(θ)‖² + 2h(θ)  brings θ close
first; if that fails or lands outside the bounds, LM restarts from the start with one
motor moved by ±¼ of its bound. The small roll weight lets the roll turn the bending
plane.
Hand-written rather than an NLP solver call per point: it is about 3x faster than
warm-started IPOPT on the 11,800 points of a collection (``scripts/bench_collect.py``).
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from himpc_cli.robot.config import IKSettings
from himpc_cli.robot.mathops import CASADI
from himpc_cli.robot.model import MotorKinematics


class UnreachableTargetError(ValueError):
    """A target the approximate model cannot reach within the motor bounds."""


class PostureIK:
    """Solves P(θ) = p point after point along a path (see module docstring)."""

    def __init__(
        self,
        kinematics: MotorKinematics,
        bounds: np.ndarray,
        settings: IKSettings | None = None,
        active_motors: list[int] | None = None,
        axes: tuple[int, ...] = (0, 1, 2),
    ) -> None:
        self.settings = settings or IKSettings()
        # tip coordinates the target fixes (0 = x, 1 = y, 2 = z); the others are free
        # (paper IV-B-1: on the real robot z is not controlled during the collection)
        self.axes = tuple(int(a) for a in axes)
        if not self.axes or sorted(set(self.axes)) != list(self.axes) or max(self.axes) > 2:
            raise ValueError(f"IK axes must be increasing indices in 0..2, got {axes}")
        self.bounds = np.asarray(bounds, dtype=float)
        n = self.bounds.size
        active = list(range(n)) if active_motors is None else list(active_motors)
        if max(active) >= len(self.settings.posture_weights) or len(active) != n:
            raise ValueError("ik.posture_weights needs one weight per motor of the robot")
        weights = np.asarray([self.settings.posture_weights[i] for i in active], dtype=float)
        self.hessian = np.diag(weights / self.bounds**2)
        fk, jac = kinematics.casadi_functions
        self._kkt = self._kkt_function(kinematics, n)
        self._last_multiplier: np.ndarray | None = None
        self._fk = fk
        self._jac = jac

    def _kkt_function(self, kinematics: MotorKinematics, n: int) -> ca.Function:
        """z = [θ; λ; p] -> [KKT residual (n+3); its Jacobian w.r.t. (θ, λ), column-major]."""
        k = len(self.axes)
        z = ca.SX.sym("z", n + 2 * k)
        theta, lam, target = z[:n], z[n : n + k], z[n + k :]
        tip = kinematics.tip_position(theta, CASADI)
        constraint = ca.vertcat(*[tip[a] for a in self.axes]) - target
        outside = ca.fmax(0.0, ca.fabs(theta / ca.DM(self.bounds)) - self.settings.barrier_start)
        barrier = self.settings.barrier_weight * ca.sum1(outside**3)
        lagrangian = (
            0.5 * ca.bilin(ca.DM(self.hessian), theta, theta) + barrier + ca.dot(lam, constraint)
        )
        residual = ca.vertcat(ca.gradient(lagrangian, theta), constraint)
        kkt = ca.jacobian(residual, z[: n + k])
        return ca.Function("ik_kkt", [z], [ca.vertcat(residual, ca.vec(kkt))])

    def _newton(self, target: np.ndarray, theta: np.ndarray) -> np.ndarray | None:
        """Newton on the KKT system from θ; None if it does not converge."""
        s = self.settings
        n = theta.size
        m = n + len(self.axes)
        target = target[list(self.axes)]
        lam = self._last_multiplier
        if lam is None:
            jac = np.asarray(self._jac(theta))[list(self.axes)]
            try:
                lam = -np.linalg.lstsq(jac.T, self.hessian @ theta, rcond=None)[0]
            except np.linalg.LinAlgError:
                return None
        for _ in range(s.max_iterations):
            out = np.asarray(self._kkt(np.concatenate([theta, lam, target]))).ravel()
            residual, kkt = out[:m], out[m:].reshape(m, m, order="F")
            try:
                step = np.linalg.solve(kkt, -residual)
            except np.linalg.LinAlgError:
                return None
            if not np.all(np.isfinite(step)):
                return None
            scale = max(1.0, float(np.max(np.abs(step[:n]) / (s.max_step * self.bounds))))
            theta = theta + step[:n] / scale
            lam = lam + step[n:] / scale
            if (
                scale == 1.0
                and np.linalg.norm(residual[n:]) < s.tolerance
                and np.max(np.abs(step[:n]) / self.bounds) < s.posture_tolerance
            ):
                if not self._is_local_minimum(kkt, n):
                    break
                self._last_multiplier = lam
                return theta
        self._last_multiplier = None
        return None

    def _is_local_minimum(self, kkt: np.ndarray, n: int) -> bool:
        """Second-order check: the Hessian of the Lagrangian is positive definite on the
        null space of the constraint Jacobian (Newton on KKT also finds saddles)."""
        null = np.linalg.svd(kkt[n:, :n])[2][len(self.axes) :].T
        return bool(np.all(np.linalg.eigvalsh(null.T @ kkt[:n, :n] @ null) > 0.0))

    def solve(
        self, target: np.ndarray, start: np.ndarray, from_far: bool = False
    ) -> tuple[np.ndarray, float]:
        """θ [rad] (n,) reaching ``target`` [m] (3,), and the residual norm [m].

        ``from_far``: the start is not a neighbouring solution (e.g. the straight home
        posture), so the Levenberg-Marquardt phase runs first instead of as a fallback.
        Raises ``UnreachableTargetError`` if no solution within the motor bounds is found.
        """
        target = np.asarray(target, dtype=float).reshape(3)
        start = np.asarray(start, dtype=float)
        theta = None if from_far else self._newton(target, start)
        if theta is None:
            theta = self._from_far(target, start)
        if theta is None:
            raise UnreachableTargetError(
                "no IK solution (Newton on the KKT conditions did not converge)"
            )
        residual = float(np.linalg.norm((target - self._tip(theta))[list(self.axes)]))
        if residual > self.settings.tolerance or not np.all(np.isfinite(theta)):
            raise UnreachableTargetError(f"no IK solution (residual {residual * 1e3:.3g} mm)")
        if np.any(np.abs(theta) > self.bounds):
            i = int(np.argmax(np.abs(theta) / self.bounds))
            raise UnreachableTargetError(
                f"IK solution needs motor {i} at {theta[i]:.1f} rad beyond "
                f"±{self.bounds[i]:.0f} rad"
            )
        return theta, residual

    def _from_far(self, target: np.ndarray, start: np.ndarray) -> np.ndarray | None:
        """LM then Newton from ``start``; if that fails or leaves the bounds, from
        ``start`` with one motor moved by ±¼ of its bound (motor 0 first, + before −),
        the first solution within the bounds (else the first solution, else None).
        Deterministic; the extra starts run only when the first one fails."""
        starts = [start]
        for i in range(start.size):
            for sign in (1.0, -1.0):
                shifted = start.copy()
                shifted[i] += sign * 0.25 * self.bounds[i]
                starts.append(shifted)
        first = None
        for candidate in starts:
            self._last_multiplier = None
            closer = self._solve_lm(target, candidate)[0]
            theta = self._newton(target, closer) if np.all(np.isfinite(closer)) else None
            if theta is None:
                continue
            if np.all(np.abs(theta) <= self.bounds):
                return theta
            first = theta if first is None else first
        return first

    def _solve_lm(self, target: np.ndarray, start: np.ndarray) -> tuple[np.ndarray, float]:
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

        axes = list(self.axes)
        error = (target - self._tip(theta))[axes]
        current = cost(theta, error)
        damping = 1e-4
        for _ in range(s.lm_iterations):
            jac = np.asarray(self._jac(theta))[axes]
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
            if np.linalg.norm(error) < 1e-3 * s.tolerance:
                break
            jac = np.asarray(self._jac(theta))[axes]
            try:
                step = h_inv @ jac.T @ np.linalg.solve(jac @ h_inv @ jac.T, error)
            except np.linalg.LinAlgError:
                break
            theta = theta + step
            error = (target - self._tip(theta))[axes]
        return theta, float(np.linalg.norm(error))

    def _tip(self, theta: np.ndarray) -> np.ndarray:
        return np.asarray(self._fk(theta)).ravel()

    def _try(
        self, theta: np.ndarray, step: np.ndarray, target: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        scale = max(1.0, float(np.max(np.abs(step) / (self.settings.max_step * self.bounds))))
        candidate = theta + step / scale
        return candidate, (target - self._tip(candidate))[list(self.axes)]

    def solve_path(
        self, targets: np.ndarray, start: np.ndarray, far_start: bool = False
    ) -> np.ndarray:
        """θ along a path: targets (N, 3) [m] -> motor positions (N, n) [rad]; ``far_start``
        when ``start`` is not a solution next to the first target (see ``solve``)."""
        out = np.empty((len(targets), np.asarray(start).size))
        self._last_multiplier = None
        theta = np.asarray(start, dtype=float)
        for i, target in enumerate(targets):
            try:
                theta, _ = self.solve(target, theta, from_far=(i == 0 and far_start))
            except UnreachableTargetError as exc:
                point = np.round(np.asarray(target) * 1e3, 3).tolist()
                raise UnreachableTargetError(f"point {i} at {point} mm: {exc}") from None
            out[i] = theta
        return out
