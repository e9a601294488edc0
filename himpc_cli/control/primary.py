"""Primary MPC for path tracking (paper eq. 5a-5h), and the horizon machinery shared with
the secondary MPC.

Indexing (N = horizon, n motors). Controls θ̇_k, k = 0..N−1; states by the integrator
model θ_{k+1} = θ_k + θ̇_k Δt from the measured θ_0 (eliminated: single shooting, so the
states are LINEAR in the controls and the motor position bounds are linear constraints).
Stage k = 0..N−1 of the cost holds the tip error of θ_{k+1} with s_{k+1}, the torque
Γ̃(θ_k, θ̇_k) needed to execute control k, the velocity θ̇_k and the slack ρ_k:

    J = ½ Σ_k ‖P̃(θ_{k+1}) − P_d,k+1 − s_{k+1} ΔP_d,k+1‖²_{W_P} + W_s (1 − s_{k+1})²
            + ‖Γ̃(θ_k, θ̇_k)‖²_{W_t} + ‖θ̇_k‖²_{W_v} + ‖ρ_k‖²_{W_ρ}

(the ½ read as applying to the whole sum), s.t. −θ_M ≤ θ_{k+1} ≤ θ_M, −θ̇_M ≤ θ̇_k ≤ θ̇_M,
−τ_M − ρ_k ≤ Γ̃_k − 3σ_τ,k,  Γ̃_k + 3σ_τ,k ≤ τ_M + ρ_k,  0 ≤ s ≤ 1,  ρ ≥ 0.
P_d,k, ΔP_d,k come from ``paths.ReferencePath.horizon`` (time dilation, see there).

Internal scaling (an exact change of variables and row scaling, so the optimum is the same):
θ̇ = θ̇_M ⊙ v (v ∈ [−1, 1]), ρ = ρ_unit ρ̄ (ρ_unit = 1e-3 τ_M), position rows divided by θ_M,
torque rows by τ_M, secondary tip rows in mm. The cost is ½‖r‖² with r the stacked
weighted residuals (√W ⊙ e), which is what the Gauss-Newton Hessian uses.

Decision vector x = [v (N·n, stage-major) | s (N) | ρ̄ (N·n)]; constraints stage-major,
g_k = [θ_{k+1}/θ_M (n) | lower torque rows (n) | upper torque rows (n)]; parameters
p = [θ_0 (n) | P_d (3N) | ΔP_d (3N) | lin], lin = [x₀ (2n), Γ̃₀ (n), vec ∂Γ̃/∂x (2n²),
σ₀ (n), vec ∂σ/∂x (2n²)] (column-major) only with ``dynamic_model = linearised``.

Derivatives: each stage's residual and constraint rows are differentiated symbolically
w.r.t. its own (θ_k, v_k, s_k, ρ̄_k) only, and the horizon Jacobian is assembled with the
chain rule ∂θ_k/∂v_j = Δt diag(θ̇_M) (j < k) (``HorizonMPC._assemble``); this is the same
SX matrix ``casadi.jacobian`` gives (tested) but far cheaper to build and evaluate.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import casadi as ca
import numpy as np

from himpc_cli.control.config import MPCConfig
from himpc_cli.control.models import ControlModels
from himpc_cli.control.sqp import LsqProblem, SQPResult, make_solver
from himpc_cli.control.status import SolveStatus
from himpc_cli.control.units import si_weights

RHO_UNIT = 1e-3
"""Slack unit as a fraction of the torque bound [-] (internal scaling)."""


@dataclass
class MPCSolution:
    """A solved horizon in physical units (N stages, n motors)."""

    status: SolveStatus
    """How the solve ended (``SolveStatus``)."""
    success: bool
    """Whether the plan may be applied."""
    iterations: int
    """Solver iterations."""
    solve_time: float
    """Solver wall time [s] (excluding the logging evaluation of the models)."""
    theta: np.ndarray
    """Planned motor positions θ_0..θ_N [rad], (N+1, n)."""
    theta_dot: np.ndarray
    """Planned motor velocities θ̇_0..θ̇_{N−1} [rad/s], (N, n)."""
    s: np.ndarray
    """Scaling factors s_1..s_N [-], (N,) (ones for the secondary)."""
    rho: np.ndarray
    """Torque slacks ρ_0..ρ_{N−1} [N·m], (N, n)."""
    tip: np.ndarray
    """Predicted tip P̃(θ_1..θ_N) [m], (N, 3) (full BNN)."""
    tip_var: np.ndarray
    """σ_P²(θ_1..θ_N) [m²], (N, 3)."""
    torque: np.ndarray
    """Γ̃(θ_k, θ̇_k) [N·m], (N, n) (full BNN)."""
    torque_std: np.ndarray
    """σ_τ(θ_k, θ̇_k) [N·m], (N, n)."""
    cost: float
    """Optimal cost (scaled internal units, comparable between steps)."""
    violation: float = float("nan")
    """Largest scaled constraint violation of the returned iterate [-]."""
    kkt: float = float("nan")
    """Scaled KKT residual of the last iteration [-] (``sqp.py``)."""
    extra: dict = field(default_factory=dict)
    detail: str = ""
    """Free text beside ``status`` (``SQPResult.detail``)."""


def shift_blocks(vec: np.ndarray, blocks: list[tuple[int, int]]) -> np.ndarray:
    """Shift a stage-major vector made of blocks (N_stages, width) by one stage, repeating
    the last stage (warm start of the next step)."""
    out, pos = [], 0
    for stages, width in blocks:
        part = vec[pos : pos + stages * width].reshape(stages, width)
        out.append(np.vstack([part[1:], part[-1:]]).ravel() if stages > 1 else part.ravel())
        pos += stages * width
    return np.concatenate(out) if out else vec.copy()


class HorizonMPC:
    """Shared construction of the single-shooting horizon (subclassed by both MPCs)."""

    def __init__(self, models: ControlModels, cfg: MPCConfig) -> None:
        if cfg.horizon < 1 or not cfg.dt > 0.0:
            raise ValueError("controller horizon must be >= 1 and dt > 0")
        if cfg.dynamic_model not in ("full", "linearised"):
            raise ValueError(
                f"controller dynamic_model must be 'full' or 'linearised', got "
                f"{cfg.dynamic_model!r}"
            )
        self.models = models
        self.cfg = cfg
        self.n = models.n
        self.N = cfg.horizon
        self.dt = float(cfg.dt)
        b = models.bounds
        self.theta_max, self.vel_max, self.tau_max = b.position, b.velocity, b.torque
        w = si_weights(cfg.weights, self.n)
        self.w_p, self.w_var = w["position"], w["variance"]
        self.w_s = float(w["scaling"][0])
        self.w_t, self.w_v, self.w_rho = w["torque"], w["velocity"], w["slack"]
        self.w_rho1 = w["slack_linear"]
        self.w_bound = w["position_bound"]
        self.linearised = cfg.dynamic_model == "linearised"
        self._warm: SQPResult | None = None
        self.last_lin = np.zeros(0)
        # build the lazily created model Functions now, not inside the first control step
        _ = models.stage_eval, models._stage_map(self.N), models.tip_jacobian_map(self.N)
        if self.linearised:
            _ = models.torque_linearisation, models.linearisation_map(self.N)
        models.prepare_compiled(self.N)
        self.problem = self._build()
        self.solver = make_solver(self.problem, self.cfg.solver, models.compile_function)

    def velocity_box(self, theta_dot0: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
        """(lbx, ubx) of the problem with every stage's scaled velocity within the dynamic
        BNN's data envelope (``velocity_envelope``, at least ``velocity_envelope_floor``
        wide) and the first stage's also within
        θ̇_measured ± a_M Δt (``max_acceleration``). Where the two exclude each other (the
        measured velocity far outside the envelope), the first stage brakes toward the
        envelope as hard as a_M allows."""
        lbx, ubx = self.problem.lbx.copy(), self.problem.ubx.copy()
        n, N = self.n, self.N
        envelope = self.models.velocity_envelope(
            float(self.cfg.velocity_envelope), float(self.cfg.velocity_envelope_floor)
        )
        if envelope is not None:
            env_lo = np.clip(envelope[0] / self.vel_max, -1.0, 1.0)
            env_hi = np.clip(envelope[1] / self.vel_max, -1.0, 1.0)
            lbx[: N * n] = np.maximum(lbx[: N * n], np.tile(env_lo, N))
            ubx[: N * n] = np.minimum(ubx[: N * n], np.tile(env_hi, N))
        a = float(self.cfg.max_acceleration)
        if a > 0.0 and theta_dot0 is not None:
            td = np.asarray(theta_dot0, float)
            acc_lo = np.clip((td - a * self.dt) / self.vel_max, -1.0, 1.0)
            acc_hi = np.clip((td + a * self.dt) / self.vel_max, -1.0, 1.0)
            lo, hi = np.maximum(lbx[:n], acc_lo), np.minimum(ubx[:n], acc_hi)
            below, above = acc_hi < lbx[:n], acc_lo > ubx[:n]
            lo[below], hi[below] = acc_hi[below], acc_hi[below]
            lo[above], hi[above] = acc_lo[above], acc_lo[above]
            lbx[:n], ubx[:n] = lo, hi
        return lbx, ubx

    def _build(self) -> LsqProblem:
        """The subclass's least-squares NLP over the horizon."""
        raise NotImplementedError

    # ------------------------------------------------------------ symbolic helpers
    @property
    def lin_size(self) -> int:
        """Linearisation parameters of one stage [-]."""
        return 4 * self.n + 4 * self.n**2

    def _lin_symbols(self) -> ca.SX:
        """lin parameters of all N stages (N · lin_size,) SX."""
        return ca.SX.sym("lin", self.N * self.lin_size)

    def _stage_lin(self, p_lin: ca.SX) -> list[ca.SX]:
        """The per-stage slices of the lin parameters (empty SX for the full model)."""
        size = self.lin_size if self.linearised else 0
        return [p_lin[k * size : (k + 1) * size] for k in range(self.N)]

    def _lin_split(self, p: ca.SX) -> tuple[ca.SX, ...]:
        n = self.n
        sizes = [2 * n, n, 2 * n * n, n, 2 * n * n]
        parts, pos = [], 0
        for size in sizes:
            parts.append(p[pos : pos + size])
            pos += size
        x0, t0, dt0, s0, ds0 = parts
        return x0, t0, ca.reshape(dt0, n, 2 * n), s0, ca.reshape(ds0, n, 2 * n)

    def _torque(self, theta: ca.SX, theta_dot: ca.SX, lin: tuple | None) -> tuple[ca.SX, ca.SX]:
        if lin is None:
            return self.models.torque_sx(theta, theta_dot)
        x0, t0, dtau, s0, dstd = lin
        dx = ca.vertcat(theta, theta_dot) - x0
        return t0 + ca.mtimes(dtau, dx), s0 + ca.mtimes(dstd, dx)

    def _slack_penalty(self, offset: int) -> np.ndarray:
        """Linear cost l (nx,) of the exact ℓ1 slack penalty W_ρ1 ρ (the slacks ρ̄ are the
        last N·n decision variables, after ``offset`` others)."""
        unit = RHO_UNIT * np.tile(self.tau_max, self.N)
        return np.concatenate([np.zeros(offset), np.tile(self.w_rho1, self.N) * unit])

    def _stage_residuals(self, tau: ca.SX, u: ca.SX, rho: ca.SX) -> list[ca.SX]:
        """√W_t Γ̃, √W_v θ̇, √W_ρ ρ (the terms both costs share)."""
        return [np.sqrt(self.w_t) * tau, np.sqrt(self.w_v) * u, np.sqrt(self.w_rho) * rho]

    def _bound_residuals(self, theta: ca.SX) -> list[ca.SX]:
        """√W_b b(θ), b = max(0, |θ|/θ_M − (1 − β)) / β per motor (``position_bound``,
        ``bound_band``); no rows when W_b is 0, so the problem is the paper's."""
        if not np.any(self.w_bound > 0.0):
            return []
        band = float(self.cfg.bound_band)
        share = ca.fabs(theta / self.theta_max)
        return [np.sqrt(self.w_bound) * ca.fmax(0.0, share - (1.0 - band)) / band]

    def _torque_rows(self, tau: ca.SX, std: ca.SX, rho: ca.SX) -> list[ca.SX]:
        """Scaled eq. 5e/5f rows with the model margin m: ((1+m)Γ̃ − t + ρ)/τ_M ≥ −1 and
        ((1+m)Γ̃ + t − ρ)/τ_M ≤ 1, t the tightening (``tightening``; m = 0 and t = cσ:
        the paper's)."""
        m = self.cfg.torque_model_margin
        t = self.tightening(std, ca.fmin)
        return [((1 + m) * tau - t + rho) / self.tau_max, ((1 + m) * tau + t - rho) / self.tau_max]

    def tightening(
        self, std: np.ndarray | ca.SX, fmin: Callable[[Any, Any], Any] = np.minimum
    ) -> np.ndarray | ca.SX:
        """t = min(cσ_τ, κ τ_M) [N·m] from σ_τ [N·m] ((N, n) numeric, ``fmin`` np.minimum;
        (n, 1) SX, ``fmin`` ca.fmin): the 3σ tightening, at most the fraction κ
        (``tightening_cap``) of the bound. Where cσ_τ exceeds the bound itself the model
        knows nothing of the torque and no plan meets the tightened bound without slack,
        which then softens the bound on the predicted torque as well (so the true torque
        can leave the bound: the cap keeps part of every bound)."""
        c, cap = self.cfg.sigma_factor, self.cfg.tightening_cap
        if cap is None:
            return c * std
        return fmin(c * std, cap * self.tau_max)

    def _stage_function(self, build, n_w: int, n_q: int, n_shared: int) -> ca.Function:
        """Wrap ``build(θ_k, u_k, w_k, q_k, shared) -> (r_k, g_k)`` (SX) as a Function that
        also returns the stage Jacobians w.r.t. θ_k, the scaled control v_k and w_k."""
        n = self.n
        th, v = ca.SX.sym("theta", n), ca.SX.sym("v", n)
        w, q, sh = ca.SX.sym("w", n_w), ca.SX.sym("q", n_q), ca.SX.sym("shared", n_shared)
        r, g = build(th, self.vel_max * v, w, q, sh)
        outs = [r, g]
        # reverse mode: a row's adjoint sweep only visits that row's own graph, so the
        # expensive rows (a network's variance, O(rP) nodes for the Laplace posterior)
        # cost ~1x their value once instead of once per input direction (~4x fewer nodes)
        rev = {"allow_forward": False}
        for e in (r, g):
            outs += [ca.jacobian(e, th, rev), ca.jacobian(e, v, rev), ca.jacobian(e, w, rev)]
        return ca.Function("stage", [th, v, w, q, sh], outs, {"cse": True})

    def _assemble(
        self,
        stage: ca.Function,
        theta0: ca.SX,
        v: ca.SX,
        w: list[ca.SX],
        w_index: list[list[int]],
        q: list[ca.SX],
        shared: list[ca.SX],
        nx: int,
    ) -> tuple[ca.SX, ca.SX, ca.SX, ca.SX]:
        """Stack the stages along the single-shooting horizon: (r, g, ∂r/∂x, ∂g/∂x), the
        Jacobians by the chain rule ∂θ_k/∂v_j = Δt diag(θ̇_M) (j < k), which keeps the
        symbolic differentiation per stage instead of over the whole horizon."""
        n = self.n
        dtheta_dv = ca.DM(np.diag(self.dt * self.vel_max))
        theta = theta0
        rs, gs, jrs, jgs = [], [], [], []
        for k in range(self.N):
            vk = v[k * n : (k + 1) * n]
            r, g, jr_t, jr_v, jr_w, jg_t, jg_v, jg_w = stage(theta, vk, w[k], q[k], shared[k])
            for val, jt, jv, jw, vals, jacs in (
                (r, jr_t, jr_v, jr_w, rs, jrs),
                (g, jg_t, jg_v, jg_w, gs, jgs),
            ):
                jac = ca.SX(val.numel(), nx)
                if k > 0:
                    block = ca.mtimes(jt, dtheta_dv)
                    jac[:, : k * n] = ca.repmat(block, 1, k)
                jac[:, k * n : (k + 1) * n] = jv
                if w_index[k]:
                    jac[:, w_index[k]] = jw
                vals.append(val)
                jacs.append(jac)
            theta = theta + self.dt * self.vel_max * vk
        return ca.vertcat(*rs), ca.vertcat(*gs), ca.vertcat(*jrs), ca.vertcat(*jgs)

    # ------------------------------------------------------------ numeric helpers
    def linearisation_params(self, theta0: np.ndarray, theta_dot0: np.ndarray) -> np.ndarray:
        """lin parameters with every stage linearised (Γ̃ and σ_τ) at x₀ = (θ_0, θ̇_0) (the
        paper's choice; empty for the full model)."""
        if not self.linearised:
            return np.zeros(0)
        x0 = np.concatenate([theta0, theta_dot0])
        t0, dtau, s0, dstd = self.models.torque_linearisation(x0)
        one = np.concatenate(
            [
                x0,
                np.asarray(t0).ravel(),
                np.asarray(dtau).ravel("F"),
                np.asarray(s0).ravel(),
                np.asarray(dstd).ravel("F"),
            ]
        )
        return np.tile(one, self.N)

    def linearisation_along(self, theta: np.ndarray, theta_dot: np.ndarray) -> np.ndarray:
        """lin parameters with stage k linearised at (θ_k, θ̇_k) of a plan, θ (N, n) [rad],
        θ̇ (N, n) [rad/s]: Γ̃ to first order, σ_τ at the stage's point (empty for the full
        model)."""
        if not self.linearised:
            return np.zeros(0)
        x = np.hstack([theta, theta_dot]).T  # (2n, N)
        t0, dtau, s0, dstd = self.models.linearise_along(x)
        n, parts = self.n, []
        for k in range(self.N):
            parts += [
                x[:, k],
                t0[:, k],
                dtau[:, 2 * n * k : 2 * n * (k + 1)].ravel("F"),
                s0[:, k],
                dstd[:, 2 * n * k : 2 * n * (k + 1)].ravel("F"),
            ]
        return np.concatenate(parts)

    def _plan_points(
        self, theta0: np.ndarray, theta_dot: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """(θ_0..θ_{N−1}, θ̇_0..θ̇_{N−1}) of the velocity plan θ̇ (N, n) from θ_0."""
        theta = theta0 + self.dt * np.vstack([np.zeros(self.n), np.cumsum(theta_dot, 0)])
        return theta[:-1], np.asarray(theta_dot, float)

    def _needs_relinearisation(self, sol: MPCSolution) -> bool:
        """Whether the full BNN breaks a tightened torque bound along ``sol`` by more than
        its accuracy: 0.1 % of the bound (an active tightened bound is met by the
        linearised model exactly and by the full BNN only to second order)."""
        return self.torque_bound_excess(sol) > 1e-3 * float(np.min(self.tau_max))

    def torque_bound_excess(self, sol: MPCSolution) -> float:
        """Largest excess of the full BNN's (1+m)|Γ̃| + cσ_τ over τ_M + ρ along a plan [N·m]
        (≤ 0: the tightened bounds hold for the model the linearisation stands for)."""
        return float(np.max(self.slack_needed(sol.torque, sol.torque_std) - sol.rho))

    def slack_needed(self, torque: np.ndarray, torque_std: np.ndarray) -> np.ndarray:
        """Slack ρ that the tightened bounds need at torques Γ̃ and σ_τ (N, n) [N·m]:
        (1+m)|Γ̃| + t − τ_M, t = ``tightening(σ_τ)`` (≤ 0 where a bound holds without one),
        (N, n) [N·m]."""
        m = self.cfg.torque_model_margin
        return (1 + m) * np.abs(torque) + self.tightening(torque_std) - self.tau_max

    def reset(self) -> None:
        """Forget the warm start."""
        self._warm = None

    def _plan_from_x(
        self, theta0: np.ndarray, x: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(θ (N+1, n), θ̇ (N, n), ρ (N, n)) from the decision vector."""
        N, n = self.N, self.n
        u = x[: N * n].reshape(N, n) * self.vel_max
        theta = theta0 + self.dt * np.vstack([np.zeros(n), np.cumsum(u, axis=0)])
        rho = self._rho_part(x).reshape(N, n) * RHO_UNIT * self.tau_max
        return theta, u, rho

    def _rho_part(self, x: np.ndarray) -> np.ndarray:
        return x[-self.N * self.n :]

    def _usable(self, res: SQPResult) -> bool:
        """Whether a solve's plan may be applied: converged, or (``apply_unconverged``)
        stopped unconverged with the last iterate kept (``SolveStatus.stopped``: the
        iteration limit, an exhausted line search, a collapsed trust region) and that
        iterate holding every constraint within its tolerance (holding instead would pose
        the same problem again next step)."""
        sc = self.cfg.solver
        return res.converged or (
            sc.apply_unconverged and res.status.stopped and res.violation <= sc.constraint_tolerance
        )

    def _solution(self, res: SQPResult, theta0: np.ndarray, s: np.ndarray) -> MPCSolution:
        theta, u, rho = self._plan_from_x(theta0, res.x)
        tip, var, tau, std = self.models.evaluate_plan(theta, u)
        return MPCSolution(
            res.status,
            self._usable(res),
            res.iterations,
            res.solve_time,
            theta,
            u,
            s,
            rho,
            tip,
            var,
            tau,
            std,
            res.cost,
            res.violation,
            res.kkt,
            detail=res.detail,
        )


class PrimaryMPC(HorizonMPC):
    """Eq. 5 on pure SX; ``solve`` returns an ``MPCSolution`` and keeps the warm start."""

    def __init__(self, models: ControlModels, cfg: MPCConfig | None = None) -> None:
        super().__init__(models, cfg or MPCConfig())

    def _build(self) -> LsqProblem:
        N, n = self.N, self.n
        v = ca.SX.sym("v", N * n)
        s = ca.SX.sym("s", N)
        rho_bar = ca.SX.sym("rho", N * n)
        theta0 = ca.SX.sym("theta0", n)
        pd = ca.SX.sym("pd", 3 * N)
        dpd = ca.SX.sym("dpd", 3 * N)
        p_parts = [theta0, pd, dpd]
        p_lin = ca.SX.sym("lin", 0)
        if self.linearised:
            p_lin = self._lin_symbols()
            p_parts.append(p_lin)

        def build(th: ca.SX, u: ca.SX, w: ca.SX, q: ca.SX, sh: ca.SX) -> tuple[ca.SX, ca.SX]:
            lin = self._lin_split(sh) if self.linearised else None
            sk, rho = w[0], RHO_UNIT * self.tau_max * w[1:]
            nxt = th + u * self.dt
            err = self.models.tip_sx(nxt) - q[:3] - sk * q[3:]
            tau, std = self._torque(th, u, lin)
            r = ca.vertcat(
                np.sqrt(self.w_p) * err,
                np.sqrt(self.w_s) * (1 - sk),
                *self._stage_residuals(tau, u, rho),
            )
            g = ca.vertcat(nxt / self.theta_max, *self._torque_rows(tau, std, rho))
            return r, g

        stage = self._stage_function(build, n + 1, 6, p_lin.numel() // N)
        w = [ca.vertcat(s[k], rho_bar[k * n : (k + 1) * n]) for k in range(N)]
        w_index = [
            [N * n + k, *range(N * n + N + k * n, N * n + N + (k + 1) * n)] for k in range(N)
        ]
        q = [ca.vertcat(pd[3 * k : 3 * k + 3], dpd[3 * k : 3 * k + 3]) for k in range(N)]
        nx = 2 * N * n + N
        r, g, jr, jg = self._assemble(stage, theta0, v, w, w_index, q, self._stage_lin(p_lin), nx)
        inf = np.inf
        lbx = np.concatenate([-np.ones(N * n), np.zeros(N), np.zeros(N * n)])
        ubx = np.concatenate([np.ones(N * n), np.ones(N), np.full(N * n, inf)])
        lbg = np.tile(np.concatenate([-np.ones(n), -np.ones(n), np.full(n, -inf)]), N)
        ubg = np.tile(np.concatenate([np.ones(n), np.full(n, inf), np.ones(n)]), N)
        return LsqProblem(
            ca.vertcat(v, s, rho_bar),
            ca.vertcat(*p_parts),
            r,
            g,
            lbx,
            ubx,
            lbg,
            ubg,
            jr,
            jg,
            self._slack_penalty(N * n + N),
        )

    def parameters(
        self,
        theta0: np.ndarray,
        pd: np.ndarray,
        dpd: np.ndarray,
        theta_dot0: np.ndarray | None = None,
        lin: np.ndarray | None = None,
    ) -> np.ndarray:
        """p from θ_0 (n,), P_d (N,3), ΔP_d (N,3) [m] and the lin parameters (default: every
        stage linearised at (θ_0, θ̇_0), θ̇_0 (n,) [rad/s])."""
        pd, dpd = np.asarray(pd, float), np.asarray(dpd, float)
        if pd.shape != (self.N, 3) or dpd.shape != (self.N, 3):
            raise ValueError(f"primary MPC reference must be ({self.N}, 3), got {pd.shape}")
        if lin is None:
            td = np.zeros(self.n) if theta_dot0 is None else np.asarray(theta_dot0, float)
            lin = self.linearisation_params(np.asarray(theta0, float), td)
        return np.concatenate([theta0, pd.ravel(), dpd.ravel(), lin])

    def initial_guess(
        self, u_init: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray | None, np.ndarray | None]:
        """(x0, lam_x0, lam_g0): the shifted previous solution (primal and dual), or
        zeros / s = 1 / ρ = 0 on the first call; ``u_init`` (N, n) [rad/s] overrides the
        velocities (e.g. the applied plan of the secondary)."""
        N, n = self.N, self.n
        blocks_x = [(N, n), (N, 1), (N, n)]
        if self._warm is None:
            x0 = np.concatenate([np.zeros(N * n), np.ones(N), np.zeros(N * n)])
            lam_x = lam_g = None
        else:
            x0 = shift_blocks(self._warm.x, blocks_x)
            lam_x = shift_blocks(self._warm.lam_x, blocks_x)
            lam_g = shift_blocks(self._warm.lam_g, [(N, self.problem.ng // N)])
        if u_init is not None:
            x0[: N * n] = np.clip(np.asarray(u_init, float) / self.vel_max, -1, 1).ravel()
        return x0, lam_x, lam_g

    def predicted_scaling(self) -> np.ndarray | None:
        """ŝ (N−1,) for the next reference: the shifted s of the last solution."""
        if self._warm is None:
            return None
        s = self._warm.x[self.N * self.n : self.N * self.n + self.N]
        return np.concatenate([s[1:], s[-1:]])[: self.N - 1]

    def solve(
        self,
        theta0: np.ndarray,
        pd: np.ndarray,
        dpd: np.ndarray,
        theta_dot0: np.ndarray | None = None,
        u_init: np.ndarray | None = None,
    ) -> MPCSolution:
        """Solve eq. 5 from the measured θ_0 (n,) [rad] for the reference (N,3) [m].

        With the linearised dynamic model, stage k is linearised along the initial guess
        (the shifted applied plan ``u_init`` (N, n) [rad/s], else the current state);
        if the full BNN's torques along the solution then break the tightened bounds, the
        dynamics are re-linearised along the solution and the problem solved again
        (``linearisation_passes``)."""
        theta0 = np.asarray(theta0, float)
        x0, lam_x, lam_g = self.initial_guess(u_init)
        if u_init is None:
            td = np.zeros(self.n) if theta_dot0 is None else np.asarray(theta_dot0, float)
            lin = self.linearisation_params(theta0, td)
        else:
            lin = self.linearisation_along(*self._plan_points(theta0, np.asarray(u_init, float)))
        N, n = self.N, self.n
        lbx, ubx = self.velocity_box(theta_dot0)
        passes, total_time, total_iterations = 0, 0.0, 0
        while True:
            p = self.parameters(theta0, pd, dpd, lin=lin)
            res = self.solver.solve(x0, p, lam_x, lam_g, lbx=lbx, ubx=ubx)
            total_time += res.solve_time
            total_iterations += res.iterations
            if not res.status.failed:  # warm start even unconverged iterates
                self._warm = res
            sol = self._solution(res, theta0, res.x[N * n : N * n + N].copy())
            if (
                not self.linearised
                or passes >= self.cfg.linearisation_passes
                or res.status.failed
                or not self._needs_relinearisation(sol)
            ):
                break
            passes += 1
            lin = self.linearisation_along(*self._plan_points(theta0, sol.theta_dot))
            x0, lam_x, lam_g = res.x, res.lam_x, res.lam_g
        self.last_lin = lin
        sol.solve_time, sol.iterations = total_time, total_iterations
        sol.extra.update(linearisation_passes=passes)
        return sol
