"""The hierarchical controller (paper Fig. 2): primary MPC, then secondary MPC, with a
safe fallback chain and a command filter.

One control step (``HiMPC.step``), at measured state θ_0, θ̇_0 and path time τ:

1. reference (P_d,k, ΔP_d,k) over the horizon from τ and the primary's shifted s; with
   tip feedback (an observer, ``feedback.py``) the disturbance estimate d̂ from the
   measured tip is subtracted from P_d,k (the primary then tracks with P̃ + d̂);
2. primary MPC (eq. 5), warm-started from the shifted APPLIED plan (velocities) and its
   own shifted s, ρ and multipliers;
3. secondary MPC (eq. 6) from the primary's solution, if enabled and the primary succeeded;
4. the applied plan is the first that succeeded of: secondary, primary, the SHIFTED
   PREVIOUS applied plan (its next control, while it has one left: at most N − 1 steps),
   and finally HOLD (command the previous command again: zero velocity). The scaling s of
   a plan is always the PRIMARY's (the secondary has none: it keeps the primary's path
   progress), stored with the applied plan for its shifted use. A solver or model error
   (``SOLVER_ERRORS``) counts as a failed solve and is logged in the status; any other
   exception is a bug and propagates. A plan whose control is not finite is not applied:
   the step holds, with the reason logged;
5. command filter: θ_cmd = θ_0 + θ̇_0 Δt projected onto the motor position bounds and onto
   the velocity bounds RELATIVE TO THE PREVIOUS COMMAND (what the backend checks), both
   shrunk by ``command_margin``; so no decision ever leaves the bounds (``clamped`` tells
   whether the projection changed the command).

The logged ``reference`` of a step is the path point it aims for, P_d,1 + s ΔP_d,1 =
P_d(τ) + s (P_d(τ + Δt) − P_d(τ)) with the applied s (without d̂), whichever plan is
applied. The path is NOT advanced here: the caller applies ``decision.theta_cmd`` and then
calls ``progress.advance(decision.s, dt)`` (s = 0 while holding).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from himpc_cli.control.config import HiMPCConfig
from himpc_cli.control.feedback import TipDisturbanceObserver
from himpc_cli.control.models import ControlModels
from himpc_cli.control.paths import PathProgress
from himpc_cli.control.primary import MPCSolution, PrimaryMPC
from himpc_cli.control.secondary import SecondaryMPC
from himpc_cli.control.status import SolveStatus


@dataclass
class ControlState:
    """What the controller needs from the robot at the start of a step."""

    theta: np.ndarray
    """Measured motor positions θ_0 [rad], (n,)."""
    theta_dot: np.ndarray
    """Measured motor velocities θ̇ [rad/s], (n,) (linearisation point of the dynamics)."""
    theta_cmd: np.ndarray | None = None
    """Previous command accepted by the backend [rad], (n,); None = θ (first step)."""
    tip: np.ndarray | None = None
    """Measured (noisy) tip position [m], (3,), at θ; None = no tip sensor (used only with
    tip feedback)."""

    @classmethod
    def from_observation(cls, obs: Any, theta_cmd: np.ndarray | None = None) -> ControlState:
        """From a backend ``Observation`` (``theta``, ``theta_dot`` and, if it has one, the
        measured ``tip``)."""
        tip = getattr(obs, "tip", None)
        return cls(
            np.asarray(obs.theta, float).copy(),
            np.asarray(obs.theta_dot, float).copy(),
            None if theta_cmd is None else np.asarray(theta_cmd, float).copy(),
            None if tip is None else np.asarray(tip, float).copy(),
        )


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
    reason: str = ""
    """Why the step holds (source ``hold``), in words; empty otherwise."""
    reference: np.ndarray = field(default_factory=lambda: np.full(3, np.nan))
    """Path point the step aims for, P_d,1 + s ΔP_d,1 [m], (3,) (without d̂)."""
    disturbance: np.ndarray = field(default_factory=lambda: np.full(3, np.nan))
    """Tip disturbance estimate d̂ the step used [m], (3,) (NaN without tip feedback)."""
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
    primary_status: SolveStatus | None = None
    """How the primary solve ended (None: no MPC solve, e.g. the pseudo-inverse)."""
    primary_detail: str = ""
    """Free text beside ``primary_status`` (a QP solver's status, an error's message)."""
    primary_time: float = float("nan")
    """Primary solve time [s]."""
    primary_iterations: int = 0
    primary_violation: float = float("nan")
    """Largest scaled constraint violation of the primary's solution [-]."""
    primary_kkt: float = float("nan")
    """Scaled KKT residual of the primary's last iteration [-]."""
    secondary_status: SolveStatus | None = None
    """How the secondary solve ended (``SKIPPED`` after a failed primary; None: no
    secondary)."""
    secondary_detail: str = ""
    """Free text beside ``secondary_status``."""
    secondary_time: float = float("nan")
    """Secondary solve time [s]."""
    secondary_iterations: int = 0
    secondary_violation: float = float("nan")
    """Largest scaled constraint violation of the secondary's solution [-] (the task
    equality rows in mm)."""
    secondary_kkt: float = float("nan")
    """Scaled KKT residual of the secondary's last iteration [-]."""
    tip_deviation: float = float("nan")
    """max |P̃(θ_sec) − P̃(θ*_prim)| over the horizon [m] (task preservation)."""
    step_time: float = float("nan")
    """Wall time of the whole step [s]."""


def filter_command(
    theta0: np.ndarray,
    theta_dot: np.ndarray,
    dt: float,
    theta_prev: np.ndarray,
    position_bounds: np.ndarray,
    velocity_bounds: np.ndarray,
    margin: float,
) -> tuple[np.ndarray, bool]:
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


SOLVER_ERRORS: tuple[type[Exception], ...] = (
    RuntimeError,
    ValueError,
    ArithmeticError,
    np.linalg.LinAlgError,
)
"""What a solve may raise and still count as a failed solve (CasADi raises RuntimeError,
numpy LinAlgError / FloatingPointError, model checks ValueError). NotImplementedError and
RecursionError, though RuntimeErrors, are bugs and propagate like every other type."""


def safe_solve(fn: Any, *args: Any, **kwargs: Any) -> Any:
    """``fn(*args, **kwargs)``, or the detail text ``"<Type>: <message>"`` of a
    ``SolveStatus.RAISED`` solve if it raised one of ``SOLVER_ERRORS`` (other exceptions
    propagate)."""
    try:
        return fn(*args, **kwargs)
    except (NotImplementedError, RecursionError):
        raise
    except SOLVER_ERRORS as exc:
        return f"{type(exc).__name__}: {exc}"


class HiMPC:
    """Hierarchical MPC (``cfg.use_secondary``) or the primary MPC alone ("MPC 1"), with
    optional tip feedback (``observer``: the disturbance estimate corrects the reference)."""

    def __init__(
        self,
        models: ControlModels,
        cfg: HiMPCConfig | None = None,
        observer: TipDisturbanceObserver | None = None,
    ) -> None:
        self.cfg = cfg or HiMPCConfig()
        p, s = self.cfg.primary, self.cfg.secondary
        if self.cfg.use_secondary and (p.horizon != s.horizon or p.dt != s.dt):
            raise ValueError("secondary MPC needs the primary's horizon and dt")
        self.models = models
        self.dt = float(p.dt)
        self.N = int(p.horizon)
        self.observer = observer
        self.primary = PrimaryMPC(models, p)
        self.secondary = SecondaryMPC(models, s) if self.cfg.use_secondary else None
        self.reset()

    def reset(self) -> None:
        """Forget warm starts, the stored plan and the disturbance estimate (call at the
        start of a run)."""
        self.primary.reset()
        if self.secondary is not None:
            self.secondary.reset()
        if self.observer is not None:
            self.observer.reset()
        self._plan: MPCSolution | None = None
        self._plan_s = np.ones(self.N)
        """The primary's s_1..s_N of the applied plan [-] (N,)."""
        self._plan_age = 0

    def _disturbance(self, state: ControlState) -> np.ndarray | None:
        """d̂ [m] (3,) after this step's measurement, None without feedback."""
        if self.observer is None:
            return None
        tip_model, tip_var = self.models.tip_numeric(np.asarray(state.theta, float))
        return self.observer.update(state.tip, tip_model, np.sqrt(tip_var))

    def step(self, state: ControlState, progress: PathProgress) -> ControlDecision:
        """One control step (see module docstring)."""
        start = time.perf_counter()
        theta0 = np.asarray(state.theta, float)
        theta_prev = theta0 if state.theta_cmd is None else np.asarray(state.theta_cmd, float)
        pd, dpd = progress.reference(self.N, self.dt, self.primary.predicted_scaling())
        decision_kw: dict[str, Any] = {}
        d_hat = self._disturbance(state)
        pd_mpc = pd
        if d_hat is not None:
            pd_mpc = pd - d_hat
            decision_kw.update(disturbance=d_hat)
        u_init = None
        if self._plan is not None and self._plan_age == 0:
            u_init = np.vstack([self._plan.theta_dot[1:], self._plan.theta_dot[-1:]])
        prim = safe_solve(self.primary.solve, theta0, pd_mpc, dpd, state.theta_dot, u_init)
        if isinstance(prim, str):
            decision_kw.update(primary_status=SolveStatus.RAISED, primary_detail=prim)
            prim = None
        else:
            decision_kw.update(
                primary_status=prim.status,
                primary_detail=prim.detail,
                primary_time=prim.solve_time,
                primary_iterations=prim.iterations,
                primary_violation=prim.violation,
                primary_kkt=prim.kkt,
            )
        sec = None
        if self.secondary is not None:
            if prim is not None and prim.success:
                sec = safe_solve(
                    self.secondary.solve, theta0, prim, state.theta_dot, self.primary.last_lin
                )
                if isinstance(sec, str):
                    decision_kw.update(secondary_status=SolveStatus.RAISED, secondary_detail=sec)
                    sec = None
                else:
                    decision_kw.update(
                        secondary_status=sec.status,
                        secondary_detail=sec.detail,
                        secondary_time=sec.solve_time,
                        secondary_iterations=sec.iterations,
                        secondary_violation=sec.violation,
                        secondary_kkt=sec.kkt,
                        tip_deviation=sec.extra.get("tip_deviation", np.nan),
                    )
            else:
                decision_kw.update(
                    secondary_status=SolveStatus.SKIPPED, secondary_detail="primary failed"
                )

        reason = ""
        if sec is not None and sec.success:
            plan, source, age, plan_s = sec, "secondary", 0, prim.s
        elif prim is not None and prim.success:
            plan, source, age, plan_s = prim, "primary", 0, prim.s
        elif self._plan is not None and self._plan_age + 1 < self.N:
            plan, source, age, plan_s = self._plan, "shifted_plan", self._plan_age + 1, self._plan_s
        else:
            plan, source, age, plan_s = None, "hold", 0, None
            reason = "no plan: the MPC(s) failed and no shifted plan is left"
        if plan is not None and not np.all(np.isfinite(plan.theta_dot[age])):
            reason = f"non-finite command from the {source} plan"
            plan, source, age, plan_s = None, "hold", 0, None

        b = self.models.bounds
        if plan is None:
            s = 0.0
            theta_cmd, clamped = filter_command(
                theta_prev,
                np.zeros_like(theta0),
                self.dt,
                theta_prev,
                b.position,
                b.velocity,
                self.cfg.command_margin,
            )
            self._plan = None
        else:
            s = float(np.clip(plan_s[age], 0.0, 1.0))
            theta_cmd, clamped = filter_command(
                theta0,
                plan.theta_dot[age],
                self.dt,
                theta_prev,
                b.position,
                b.velocity,
                self.cfg.command_margin,
            )
            self._plan, self._plan_s, self._plan_age = plan, np.array(plan_s, float), age
            decision_kw.update(
                tip_pred=plan.tip[age],
                tip_std=np.sqrt(plan.tip_var[age]),
                torque_pred=plan.torque[age],
                torque_std=plan.torque_std[age],
                slack=plan.rho[age],
            )
        decision = ControlDecision(
            theta_cmd=theta_cmd,
            theta_dot_cmd=(theta_cmd - theta_prev) / self.dt,
            s=s,
            source=source,
            clamped=clamped,
            reason=reason,
            reference=pd[0] + s * dpd[0],
            **decision_kw,
        )
        decision.step_time = time.perf_counter() - start
        return decision
