"""Secondary MPC for uncertainty minimisation (paper eq. 6a-6h).

Given the primary's plan θ*_1..θ*_N, it re-plans the controls of the same horizon (same
indexing and scaling as ``primary.py``) to

    min ½ Σ_k ‖σ_P²(θ_{k+1})‖²_{W_σP} + ‖Γ̃(θ_k, θ̇_k)‖²_{W_t} + ‖θ̇_k‖²_{W_v} + ‖ρ_k‖²_{W_ρ}
              + ‖b(θ_{k+1})‖²_{W_b}

(the last term, beyond the paper, keeps the posture off the motor position bounds:
``_bound_residuals``)

s.t. the primary's position, velocity and (3σ-tightened, ρ-softened) torque bounds and the
task equality P̃(θ_{k+1}) = P̃(θ*_{k+1}) for k = 0..N−1 (rows scaled to mm), so that only
self-motions of the redundant tool are used. It starts from the primary's solution (which
is feasible for the equality) and its own shifted multipliers.

Decision vector x = [v (N·n) | ρ̄ (N·n)]; parameters p = [θ_0 (n) | P̃* (3N) | lin].
"""

from __future__ import annotations

from collections.abc import Callable

import casadi as ca
import numpy as np

from himpc_cli.control.config import MPCConfig, secondary_defaults
from himpc_cli.control.models import ControlModels
from himpc_cli.control.primary import RHO_UNIT, HorizonMPC, MPCSolution, shift_blocks
from himpc_cli.control.sqp import LsqProblem, NumericRows, SQPResult

TIP_UNIT = 1e-3
"""Row scale of the task equality [m] (rows in mm)."""
RESTORE_TOLERANCE = 1e-4
"""The restored tips meet their targets to this fraction of the constraint tolerance [-].
Near convergence the trust region's ratio test compares a predicted decrease of ~1e-6 of
the cost with the merit's change, whose violation term μ‖viol‖₁ has μ up to 1e10: at a
looser target the restore's leftover violation can outweigh the decrease, so that every
step is rejected and the region collapses short of convergence. Newton converges
quadratically there: the tight target costs about one more (cheap) iteration."""


class SecondaryMPC(HorizonMPC):
    """Eq. 6 on pure SX; ``solve`` takes the primary's ``MPCSolution``."""

    def __init__(self, models: ControlModels, cfg: MPCConfig | None = None) -> None:
        super().__init__(models, cfg or secondary_defaults())
        if self._numeric_variance:
            self.models.kin.var_batch.prepare(self.N)

    def _build(self) -> LsqProblem:
        N, n = self.N, self.n
        self._derivative_cache: tuple[bytes, tuple] | None = None
        self._stage_curvature = self._second_order()
        v = ca.SX.sym("v", N * n)
        rho_bar = ca.SX.sym("rho", N * n)
        theta0 = ca.SX.sym("theta0", n)
        target = ca.SX.sym("tip_target", 3 * N)
        p_parts = [theta0, target]
        p_lin = ca.SX.sym("lin", 0)
        if self.linearised:
            p_lin = self._lin_symbols()
            p_parts.append(p_lin)

        def build(th: ca.SX, u: ca.SX, w: ca.SX, q: ca.SX, sh: ca.SX) -> tuple[ca.SX, ca.SX]:
            lin = self._lin_split(sh) if self.linearised else None
            rho = RHO_UNIT * self.tau_max * w
            nxt = th + u * self.dt
            tau, std = self._torque(th, u, lin)
            r = ca.vertcat(
                np.sqrt(self.w_var) * self.models.tip_var_sx(nxt),
                *self._stage_residuals(tau, u, rho),
                *self._bound_residuals(nxt),
            )
            g = ca.vertcat(
                nxt / self.theta_max,
                *self._torque_rows(tau, std, rho),
                (self.models.tip_sx(nxt) - q) / TIP_UNIT,
            )
            return r, g

        stage = self._stage_function(build, n, 3, p_lin.numel() // N)
        w = [rho_bar[k * n : (k + 1) * n] for k in range(N)]
        w_index = [list(range(N * n + k * n, N * n + (k + 1) * n)) for k in range(N)]
        q = [target[3 * k : 3 * k + 3] for k in range(N)]
        r, g, jr, jg = self._assemble(
            stage, theta0, v, w, w_index, q, self._stage_lin(p_lin), 2 * N * n
        )
        inf = np.inf
        lbx = np.concatenate([-np.ones(N * n), np.zeros(N * n)])
        ubx = np.concatenate([np.ones(N * n), np.full(N * n, inf)])
        lbg = np.tile(np.concatenate([-np.ones(n), -np.ones(n), np.full(n, -inf), np.zeros(3)]), N)
        ubg = np.tile(np.concatenate([np.ones(n), np.full(n, inf), np.ones(n), np.zeros(3)]), N)
        numeric = None
        if self._numeric_variance:
            per_stage = r.numel() // N  # each stage's rows start with its 3 variance rows
            rows = (per_stage * np.arange(N)[:, None] + np.arange(3)[None, :]).ravel()
            numeric = NumericRows(rows, self._variance_rows)
        return LsqProblem(
            ca.vertcat(v, rho_bar),
            ca.vertcat(*p_parts),
            r,
            g,
            lbx,
            ubx,
            lbg,
            ubg,
            jr,
            jg,
            self._slack_penalty(N * n),
            self._curvature,
            self._restore,
            numeric,
        )

    @property
    def _numeric_variance(self) -> bool:
        """Whether σ_P² and its derivatives come from the kinematic group's batched numeric
        form (a trained BNN) rather than the SX graph (closed-form stand-in models)."""
        kin = self.models.kin
        return kin.var_batch is not None and kin.var_hessian_gn is not None

    def _variance_derivatives(self, post: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """σ_P² (3, N), ∂σ_P²/∂θ (3, N, n) and its Gauss-Newton Hessian (3, N, n, n) at the
        planned postures θ_1..θ_N ``post`` (N, n); the last evaluation is kept, since the
        QP data and the curvature of an iterate need the same one."""
        key = post.tobytes()
        if self._derivative_cache is None or self._derivative_cache[0] != key:
            self._derivative_cache = (key, self.models.kin.var_batch.derivatives(post.T))
        return self._derivative_cache[1]

    def _variance_rows(
        self, x: np.ndarray, p: np.ndarray, jacobian: bool
    ) -> tuple[np.ndarray, np.ndarray | None]:
        """The variance rows √W_σP σ_P²(θ_{k+1}) of r, stage-major (3N,), and with
        ``jacobian`` their ∂/∂x (3N, nx): θ_{k+1} depends on v_0..v_k by Δt diag(θ̇_M)."""
        N, n = self.N, self.n
        theta, _, _ = self._plan_from_x(p[:n], x)
        root_w = np.sqrt(self.w_var)
        if not jacobian:
            return (root_w[:, None] * self.models.kin.var_batch(theta[1:].T)).T.ravel(), None
        var, dvar, _ = self._variance_derivatives(theta[1:])
        rows = (root_w[:, None] * var).T.ravel()
        block = root_w[:, None, None] * dvar * (self.dt * self.vel_max)  # (3, N, n)
        causal = np.tril(np.ones((N, N)))  # stage k <- controls j <= k
        jac_v = block.transpose(1, 0, 2)[:, :, None, :] * causal[:, None, :, None]
        jac = np.zeros((3 * N, x.size))
        jac[:, : N * n] = jac_v.reshape(3 * N, N * n)
        return rows, jac

    def _restore(self, x: np.ndarray, p: np.ndarray, iterations: int = 8) -> np.ndarray | None:
        """x with the velocities changed so that every P̃(θ_{k+1}) meets its target (eq. 6g)
        to ``RESTORE_TOLERANCE`` of the constraint tolerance: Newton's least-norm projection
        of each θ_{k+1} onto its target's self-motion manifold (the stages decouple in θ),
        then the velocities that reach the projected postures. None if it does not
        converge."""
        N, n = self.N, self.n
        theta, _, _ = self._plan_from_x(p[:n], x)
        target = p[n : n + 3 * N].reshape(N, 3)
        post = theta[1:].copy()
        tol = RESTORE_TOLERANCE * self.cfg.solver.constraint_tolerance * TIP_UNIT
        tip_map = self.models.tip_jacobian_map(N)
        for _ in range(iterations + 1):
            tip, jac = tip_map(post.T)
            err = tip.T - target  # (N, 3)
            if not np.all(np.isfinite(err)):
                return None
            if float(np.max(np.abs(err))) <= tol:
                u = np.diff(np.vstack([theta[:1], post]), axis=0) / self.dt
                out = x.copy()
                out[: N * n] = (u / self.vel_max).ravel()
                return out
            j = jac.reshape(3, N, n).transpose(1, 0, 2)  # (N, 3, n)
            jjt = np.einsum("kij,klj->kil", j, j)
            try:
                step = np.linalg.solve(jjt, err[:, :, None])[:, :, 0]
            except np.linalg.LinAlgError:
                return None
            post -= np.einsum("kij,ki->kj", j, step)
        return None

    def _second_order(self) -> Callable[[np.ndarray, np.ndarray], np.ndarray]:
        """(θ_1..θ_N (n, N), λ (3, N)) -> C_1..C_N (N, n, n): the second-order terms of stage k that
        Gauss-Newton drops, ∇²_θ [λ_kᵀ P̃(θ) + Σ_a W_a σ²_a(θ_{k+1}) σ²_a(θ)] (the σ² weights
        held at the stage's value).

        Task equality: its multipliers λ_k (per m) times the tip model's curvature, the
        curvature of the self-motion manifold the iterates move on (without it every
        step leaves the equality: the Maratos effect, and slow convergence).
        Variance: the residual σ_P² never comes near zero (it is at least β⁻¹), so
        JᵣᵀJᵣ = W ∇σ²∇σ²ᵀ alone models ½ W (σ²)² as if σ² could be driven linearly to zero
        and the QP step runs off along the self-motions; the exact Hessian adds
        W σ² ∇²σ², here with ∇²σ² by its Gauss-Newton part 2 s² JᵀΣJ (the quantity of
        ``CasadiBNN.var_hessian_gn``, computed by ``BatchedVariance.derivatives`` and added
        in ``_curvature`` for a trained BNN; this map then holds the task part only).
        The sum can be indefinite: ``_curvature`` keeps its positive part.
        """
        if self._numeric_variance:  # the variance's part is added by ``_curvature``
            return self.models.tip_curvature_map(self.N)
        # closed-form stand-in models: the task's and the variance's exact Hessian, one SX map
        th, lam = ca.SX.sym("theta", self.n), ca.SX.sym("lam", 3)
        task_hess, _ = ca.hessian(ca.dot(lam, self.models.tip_sx(th)), th)
        weight = ca.SX.sym("w", 3)
        var = self.models.tip_var_sx(th)
        hess, _ = ca.hessian(ca.dot(weight, var), th)
        var_fn = ca.Function("variance_terms", [th, weight], [hess], {"cse": True})
        block = task_hess + var_fn(th, ca.DM(self.w_var) * var)
        stage = self.models.numeric(
            ca.Function("stage_curvature", [th, lam], [block], {"cse": True}).map(self.N)
        )
        n, n_stages = self.n, self.N
        return lambda theta, lam_k: (
            stage(theta, lam_k)[0].reshape(n, n_stages, n).transpose(1, 0, 2)
        )

    def _curvature(self, x: np.ndarray, p: np.ndarray, lam_g: np.ndarray) -> np.ndarray:
        """Σ_k M_kᵀ C_k M_k (nx, nx) at (x, λ_g), M_k = ∂θ_{k+1}/∂x = [D … D 0 …] (k+1
        blocks D = Δt diag(θ̇_M)): H_vv[i, j] = D (Σ_{k ≥ max(i, j)} C_k) D."""
        N, n = self.N, self.n
        theta, _, _ = self._plan_from_x(p[:n], x)
        lam_task = lam_g.reshape(N, 3 * n + 3)[:, 3 * n :] / TIP_UNIT
        blocks = self._stage_curvature(theta[1:].T, lam_task.T)  # (N, n, n): C_k
        if self._numeric_variance:  # + Σ_a W_a σ²_a ∇²σ²_a, ∇²σ² by its Gauss-Newton part
            var, _, hess = self._variance_derivatives(theta[1:])
            blocks = blocks + np.einsum("a,ak,akij->kij", self.w_var, var, hess)
        # positive part of each 5×5 block (batched eigh): the QP must stay convex, and a
        # uniform shift of the whole Hessian instead would over-damp every direction
        w, v = np.linalg.eigh(0.5 * (blocks + blocks.transpose(0, 2, 1)))
        blocks = np.einsum("kij,kj,klj->kil", v, np.maximum(w, 0.0), v)
        suffix = np.cumsum(blocks[::-1], axis=0)[::-1]  # Σ_{k ≥ j} C_k
        d = np.tile(self.dt * self.vel_max, N)
        stage = np.maximum.outer(np.arange(N), np.arange(N))  # block (i, j) <- max(i, j)
        hvv = suffix[stage].transpose(0, 2, 1, 3).reshape(N * n, N * n)
        out = np.zeros((x.size, x.size))
        out[: N * n, : N * n] = d[:, None] * hvv * d[None, :]
        return out

    def parameters(self, theta0: np.ndarray, tip_target: np.ndarray, lin: np.ndarray) -> np.ndarray:
        """p from θ_0 (n,), the primary's P̃(θ*_1..θ*_N) (N, 3) [m] and lin parameters."""
        return np.concatenate([theta0, np.asarray(tip_target, float).ravel(), lin])

    def solve(
        self,
        theta0: np.ndarray,
        primary: MPCSolution,
        theta_dot0: np.ndarray | None = None,
        lin: np.ndarray | None = None,
    ) -> MPCSolution:
        """Solve eq. 6 from θ_0 (n,) keeping the tip plan of ``primary``.

        Starts from the shifted previous secondary plan (it is on the self-motions this
        problem prefers; the primary's plan only fixes the tip targets) and, if that solve
        does not converge, from the primary's plan (``lin``: the primary's linearisation).
        The dynamics are linearised along the starting plan and, if the full BNN's
        torques along the solution break the tightened bounds, re-linearised along it
        (``linearisation_passes``). The slacks are held at the primary's (in a
        re-linearised pass, raised to what that pass's start needs; a shifted plan that
        needs more than the primary's is no start). All starts and
        passes share one budget of ``solver.max_iterations`` SQP iterations, which bounds
        the step's time."""
        N, n = self.N, self.n
        theta0 = np.asarray(theta0, float)
        x_primary = np.concatenate(
            [
                (primary.theta_dot / self.vel_max).ravel(),
                (primary.rho / (RHO_UNIT * self.tau_max)).ravel(),
            ]
        )
        # the secondary keeps the primary's slacks: it may not soften a torque bound more
        # than the primary had to (its plan stays feasible), else a steep variance cost
        # buys self-motions with slack, i.e. with torques beyond the bounds; and where
        # the primary needed slack, trading slack against self-motion leaves the trust
        # region stalling short of convergence (more fallback steps)
        rho_held = primary.rho.ravel() / (RHO_UNIT * np.tile(self.tau_max, N))
        lbx, ubx = self.velocity_box(theta_dot0)
        lbx[N * n :] = ubx[N * n :] = np.maximum(rho_held, 0.0)  # fixed: they leave the QP
        starts = []
        if self._warm is not None:
            x_shifted = shift_blocks(self._warm.x, [(N, n), (N, n)])
            lin_shifted = self._feasible_torque_linearisation(theta0, x_shifted, lbx[N * n :])
            if lin_shifted is not None:
                starts.append(
                    (
                        x_shifted,
                        shift_blocks(self._warm.lam_x, [(N, n), (N, n)]),
                        shift_blocks(self._warm.lam_g, [(N, self.problem.ng // N)]),
                        lin_shifted,
                    )
                )
        # the primary's plan holds the task equality exactly and is feasible with its own
        # slacks: the start that always works (a shifted plan may not, e.g. near the
        # singular straight posture, where the linearised task equality is rank deficient)
        starts.append((x_primary, None, None, lin))
        total_time, total_iterations = 0.0, 0
        budget = int(self.cfg.solver.max_iterations)  # shared by the starts and passes
        for x0, lam_x, lam_g, lin0 in starts:
            res, sol, passes, elapsed, iterations = self._solve_from(
                theta0, primary, x0, lam_x, lam_g, lin0, lbx, ubx, budget - total_iterations
            )
            total_time += elapsed
            total_iterations += iterations
            if res.converged or total_iterations >= budget:
                break
        self._warm = res if not res.status.failed else self._warm
        sol.solve_time, sol.iterations = total_time, total_iterations
        sol.extra.update(
            tip_deviation=float(np.max(np.abs(sol.tip - primary.tip))), linearisation_passes=passes
        )
        return sol

    def _feasible_torque_linearisation(
        self, theta0: np.ndarray, x: np.ndarray, rho_held: np.ndarray
    ) -> np.ndarray | None:
        """The linearisation along the shifted plan ``x`` (scaled decision vector), or
        None where its torque rows are violated with the held slacks ``rho_held``
        (scaled, (N·n,)): the full BNN (exact there) breaks a tightened bound along it by
        more than its accuracy (as ``_needs_relinearisation``). Such a start cannot
        become feasible by a self-motion the QP finds: off the dynamic data (a Laplace σ_τ
        that grows there) its QPs are infeasible, each elastic QP is costly and the
        start would use up the step's iteration budget."""
        N, n = self.N, self.n
        u = x[: N * n].reshape(N, n) * self.vel_max
        lin = self.linearisation_along(*self._plan_points(theta0, u))
        if not self.linearised:
            return lin
        stages = lin.reshape(N, self.lin_size)  # per stage [x, Γ̃, ∂Γ̃, σ_τ, ∂σ_τ] (_lin_split)
        tau = stages[:, 2 * n : 3 * n]
        std = stages[:, 3 * n + 2 * n * n : 4 * n + 2 * n * n]
        rho = rho_held.reshape(N, n) * RHO_UNIT * self.tau_max
        if float(np.max(self.slack_needed(tau, std) - rho)) > 1e-3 * float(np.min(self.tau_max)):
            return None
        return lin

    def _slacks_for_start(
        self, sol: MPCSolution, lbx: np.ndarray, ubx: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """The variable bounds of a re-linearised pass, with the held slacks raised to
        what the full BNN says the pass's start ``sol`` needs: ρ ≥ (1+m)|Γ̃| + cσ_τ − τ_M
        along it (the new linearisation is exact there), so the start is feasible.

        Without this, a start whose full-BNN σ_τ exceeds the linearised one (off the
        dynamic data, e.g. near home with the Laplace σ_τ) leaves every QP of the pass
        infeasible and the step falls back. The raised slacks are held too: the
        secondary softens a bound only as far as its own start needs, never to buy
        variance."""
        N, n = self.N, self.n
        needed = self.slack_needed(sol.torque, sol.torque_std)
        scaled = (needed / (RHO_UNIT * self.tau_max)).ravel()
        lbx, ubx = lbx.copy(), ubx.copy()
        held = np.maximum(lbx[N * n :], scaled)
        lbx[N * n :] = ubx[N * n :] = held
        return lbx, ubx

    def _solve_from(
        self,
        theta0: np.ndarray,
        primary: MPCSolution,
        x0: np.ndarray,
        lam_x: np.ndarray | None,
        lam_g: np.ndarray | None,
        lin: np.ndarray | None,
        lbx: np.ndarray,
        ubx: np.ndarray,
        budget: int,
    ) -> tuple[SQPResult, MPCSolution, int, float, int]:
        """One start of ``solve`` within ``budget`` SQP iterations (≥ 1): (result,
        solution, re-linearisations, time, iterations)."""
        N, n = self.N, self.n
        if lin is None:
            u0 = x0[: N * n].reshape(N, n) * self.vel_max
            lin = self.linearisation_along(*self._plan_points(theta0, u0))
        passes, total_time, total_iterations = 0, 0.0, 0
        while True:
            p = self.parameters(theta0, primary.tip, lin)
            res = self.solver.solve(
                x0,
                p,
                lam_x,
                lam_g,
                lbx=lbx,
                ubx=ubx,
                max_iterations=max(1, budget - total_iterations),
            )
            total_time += res.solve_time
            total_iterations += res.iterations
            sol = self._solution(res, theta0, np.ones(N))
            if (
                not self.linearised
                or passes >= self.cfg.linearisation_passes
                or total_iterations >= budget
                or res.status.failed
                or not self._needs_relinearisation(sol)
            ):
                return res, sol, passes, total_time, total_iterations
            passes += 1
            lin = self.linearisation_along(*self._plan_points(theta0, sol.theta_dot))
            lbx, ubx = self._slacks_for_start(sol, lbx, ubx)
            x0, lam_x, lam_g = np.clip(res.x, lbx, ubx), res.lam_x, res.lam_g
