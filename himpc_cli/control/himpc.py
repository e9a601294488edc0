"""The hierarchical controller (paper Fig. 2): primary MPC, then secondary MPC, with a
safe fallback chain and a command filter.

One control step (``HiMPC.step``), at measured state θ_0, θ̇_0 and path time τ:

1. reference (P_d,k, ΔP_d,k) over the horizon from τ and the primary's shifted s;
2. primary MPC (eq. 5), warm-started from the shifted APPLIED plan (velocities) and its
   own shifted s, ρ and multipliers;
3. secondary MPC (eq. 6) from the primary's solution, if enabled and the primary succeeded;
4. the applied plan is the first that succeeded of: secondary, primary, the SHIFTED
   PREVIOUS applied plan (its next control, while it has one left: at most N − 1 steps),
   and finally HOLD (command the previous command again: zero velocity);
5. command filter: θ_cmd = θ_0 + θ̇_0 Δt projected onto the motor position bounds and onto
   the velocity bounds RELATIVE TO THE PREVIOUS COMMAND (what the backend checks), both
   shrunk by ``command_margin``; so no decision ever leaves the bounds (``clamped`` tells
   whether the projection changed the command).

The path is NOT advanced here: the caller applies ``decision.theta_cmd`` and then calls
``progress.advance(decision.s, dt)`` (s = 0 while holding).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from himpc_cli.control.config import HiMPCConfig
from himpc_cli.control.models import ControlModels
from himpc_cli.control.paths import PathProgress
from himpc_cli.control.primary import MPCSolution, PrimaryMPC
from himpc_cli.control.secondary import SecondaryMPC


@dataclass
class ControlState:
    """What the controller needs from the robot at the start of a step."""

    theta: np.ndarray
    """Measured motor positions θ_0 [rad], (n,)."""
    theta_dot: np.ndarray
    """Measured motor velocities θ̇ [rad/s], (n,) (linearisation point of the dynamics)."""
    theta_cmd: np.ndarray | None = None
    """Previous command accepted by the backend [rad], (n,); None = θ (first step)."""

    @classmethod
    def from_observation(cls, obs: Any, theta_cmd: np.ndarray | None = None) -> ControlState:
        """From a backend ``Observation`` (anything with ``theta`` and ``theta_dot``)."""
        return cls(np.asarray(obs.theta, float).copy(), np.asarray(obs.theta_dot, float).copy(),
                   None if theta_cmd is None else np.asarray(theta_cmd, float).copy())


@dataclass
class ControlDecision:
    """One control step's output and its log record (SI units)."""

    theta_cmd: np.ndarray
    """Motor position command for the end of the period [rad], (n,)."""
    theta_dot_cmd: np.ndarray
    """Commanded velocity (θ_cmd − previous command) / Δt [rad/s], (n,)."""
    s: float
    """Scaling factor the path time advances with [-]."""
    source: str
    """Which plan was applied: secondary, primary, shifted_plan, hold or pinv."""
    clamped: bool = False
    """Whether the command filter changed the command."""
    reference: np.ndarray = field(default_factory=lambda: np.full(3, np.nan))
    """Target of the first predicted tip, P_d,1 + s ΔP_d,1 [m], (3,)."""
    tip_pred: np.ndarray = field(default_factory=lambda: np.full(3, np.nan))
    """BNN-predicted tip at the commanded θ_1, P̃(θ_1) [m], (3,)."""
    tip_std: np.ndarray = field(default_factory=lambda: np.full(3, np.nan))
    """σ_P(θ_1) [m], (3,)."""
    torque_pred: np.ndarray | None = None
    """Γ̃(θ_0, θ̇_0) of the applied control [N·m], (n,)."""
    torque_std: np.ndarray | None = None
    """σ_τ(θ_0, θ̇_0) [N·m], (n,)."""
    slack: np.ndarray | None = None
    """ρ_0 of the applied plan [N·m], (n,)."""
    primary_status: str = ""
    primary_time: float = float("nan")
    """Primary solve time [s]."""
    primary_iterations: int = 0
    secondary_status: str = ""
    secondary_time: float = float("nan")
    """Secondary solve time [s]."""
    secondary_iterations: int = 0
    tip_deviation: float = float("nan")
    """max |P̃(θ_sec) − P̃(θ*_prim)| over the horizon [m] (task preservation)."""
    step_time: float = float("nan")
    """Wall time of the whole step [s]."""

    def as_record(self) -> dict[str, Any]:
        """Flat dict of scalars and lists for logging."""
        out: dict[str, Any] = {}
        for key, value in self.__dict__.items():
            out[key] = value.tolist() if isinstance(value, np.ndarray) else value
        return out


def filter_command(theta0: np.ndarray, theta_dot: np.ndarray, dt: float,
                   theta_prev: np.ndarray, position_bounds: np.ndarray,
                   velocity_bounds: np.ndarray, margin: float) -> tuple[np.ndarray, bool]:
    """θ_0 + θ̇ Δt projected onto |θ| ≤ (1−m) θ_M and |θ − θ_prev| ≤ (1−m) θ̇_M Δt;
    returns (θ_cmd, clamped). ``theta_prev`` must be within the position bounds."""
    raw = np.asarray(theta0, float) + np.asarray(theta_dot, float) * dt
    if not np.all(np.isfinite(raw)):
        raw = np.asarray(theta_prev, float).copy()
    shrink = 1.0 - margin
    lo = np.maximum(-shrink * position_bounds, theta_prev - shrink * velocity_bounds * dt)
    hi = np.minimum(shrink * position_bounds, theta_prev + shrink * velocity_bounds * dt)
    hi = np.maximum(hi, lo)
    cmd = np.clip(raw, lo, hi)
    return cmd, bool(np.any(np.abs(cmd - raw) > 1e-12 * (1.0 + np.abs(raw))))


class HiMPC:
    """Hierarchical MPC (``cfg.use_secondary``) or the primary MPC alone ("MPC 1")."""

    def __init__(self, models: ControlModels, cfg: HiMPCConfig | None = None) -> None:
        self.cfg = cfg or HiMPCConfig()
        p, s = self.cfg.primary, self.cfg.secondary
        if self.cfg.use_secondary and (p.horizon != s.horizon or p.dt != s.dt):
            raise ValueError("secondary MPC needs the primary's horizon and dt")
        self.models = models
        self.dt = float(p.dt)
        self.N = int(p.horizon)
        self.primary = PrimaryMPC(models, p)
        self.secondary = SecondaryMPC(models, s) if self.cfg.use_secondary else None
        self.reset()

    def reset(self) -> None:
        """Forget warm starts and the stored plan (call at the start of a run)."""
        self.primary.reset()
        if self.secondary is not None:
            self.secondary.reset()
        self._plan: MPCSolution | None = None
        self._plan_age = 0

    @staticmethod
    def _safe(fn: Any, *args: Any, **kwargs: Any) -> MPCSolution | str:
        try:
            return fn(*args, **kwargs)
        except Exception as exc:  # a solver or model exception counts as a failed solve
            return f"failed: {type(exc).__name__}: {exc}"

    def step(self, state: ControlState, progress: PathProgress) -> ControlDecision:
        """One control step (see module docstring)."""
        start = time.perf_counter()
        theta0 = np.asarray(state.theta, float)
        theta_prev = theta0 if state.theta_cmd is None else np.asarray(state.theta_cmd, float)
        pd, dpd = progress.reference(self.N, self.dt, self.primary.predicted_scaling())
        u_init = None
        if self._plan is not None and self._plan_age == 0:
            u_init = np.vstack([self._plan.theta_dot[1:], self._plan.theta_dot[-1:]])
        prim = self._safe(self.primary.solve, theta0, pd, dpd, state.theta_dot, u_init)
        decision_kw: dict[str, Any] = {}
        if isinstance(prim, str):
            decision_kw.update(primary_status=prim)
            prim = None
        else:
            decision_kw.update(primary_status=prim.status, primary_time=prim.solve_time,
                               primary_iterations=prim.iterations)
        sec = None
        if self.secondary is not None:
            if prim is not None and prim.success:
                sec = self._safe(self.secondary.solve, theta0, prim, state.theta_dot,
                                 self.primary.last_lin)
                if isinstance(sec, str):
                    decision_kw.update(secondary_status=sec)
                    sec = None
                else:
                    decision_kw.update(secondary_status=sec.status,
                                       secondary_time=sec.solve_time,
                                       secondary_iterations=sec.iterations,
                                       tip_deviation=sec.extra.get("tip_deviation", np.nan))
            else:
                decision_kw.update(secondary_status="skipped: primary failed")

        if sec is not None and sec.success:
            plan, source, age, s = sec, "secondary", 0, float(prim.s[0])
        elif prim is not None and prim.success:
            plan, source, age, s = prim, "primary", 0, float(prim.s[0])
        elif self._plan is not None and self._plan_age + 1 < self.N:
            plan, source, age = self._plan, "shifted_plan", self._plan_age + 1
            s = float(self._plan.s[age])
        else:
            plan, source, age, s = None, "hold", 0, 0.0

        b = self.models.bounds
        if plan is None:
            u = np.zeros_like(theta0)
            theta_cmd, clamped = filter_command(theta_prev, u, self.dt, theta_prev, b.position,
                                                b.velocity, self.cfg.command_margin)
            self._plan = None
        else:
            u = plan.theta_dot[age]
            theta_cmd, clamped = filter_command(theta0, u, self.dt, theta_prev, b.position,
                                                b.velocity, self.cfg.command_margin)
            self._plan, self._plan_age = plan, age
            decision_kw.update(tip_pred=plan.tip[age], tip_std=np.sqrt(plan.tip_var[age]),
                               torque_pred=plan.torque[age], torque_std=plan.torque_std[age],
                               slack=plan.rho[age])
        k = min(age, self.N - 1)
        decision = ControlDecision(theta_cmd=theta_cmd,
                                   theta_dot_cmd=(theta_cmd - theta_prev) / self.dt,
                                   s=float(np.clip(s, 0.0, 1.0)), source=source,
                                   clamped=clamped, reference=pd[k] + s * dpd[k], **decision_kw)
        decision.step_time = time.perf_counter() - start
        return decision
