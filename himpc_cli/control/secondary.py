"""Secondary MPC for uncertainty minimisation (paper eq. 6a-6h).

Given the primary's plan θ*_1..θ*_N, it re-plans the controls of the same horizon (same
indexing and scaling as ``primary.py``) to

    min ½ Σ_k ‖σ_P²(θ_{k+1})‖²_{W_σP} + ‖Γ̃(θ_k, θ̇_k)‖²_{W_t} + ‖θ̇_k‖²_{W_v} + ‖ρ_k‖²_{W_ρ}

s.t. the primary's position, velocity and (3σ-tightened, ρ-softened) torque bounds and the
task equality P̃(θ_{k+1}) = P̃(θ*_{k+1}) for k = 0..N−1 (rows scaled to mm), so that only
self-motions of the redundant tool are used. It starts from the primary's solution (which
is feasible for the equality) and its own shifted multipliers.

Decision vector x = [v (N·n) | ρ̄ (N·n)]; parameters p = [θ_0 (n) | P̃* (3N) | lin].
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from himpc_cli.control.config import MPCConfig
from himpc_cli.control.models import ControlModels
from himpc_cli.control.primary import RHO_UNIT, HorizonMPC, MPCSolution, shift_blocks
from himpc_cli.control.sqp import LsqProblem

TIP_UNIT = 1e-3
"""Row scale of the task equality [m] (rows in mm)."""


class SecondaryMPC(HorizonMPC):
    """Eq. 6 on pure SX; ``solve`` takes the primary's ``MPCSolution``."""

    def __init__(self, models: ControlModels, cfg: MPCConfig | None = None) -> None:
        super().__init__(models, cfg or MPCConfig())

    def _build(self) -> LsqProblem:
        N, n = self.N, self.n
        v = ca.SX.sym("v", N * n)
        rho_bar = ca.SX.sym("rho", N * n)
        theta0 = ca.SX.sym("theta0", n)
        target = ca.SX.sym("tip_target", 3 * N)
        p_parts = [theta0, target]
        p_lin = ca.SX.sym("lin", 0)
        if self.linearised:
            p_lin, _ = self._lin_symbols()
            p_parts.append(p_lin)

        def build(th: ca.SX, u: ca.SX, w: ca.SX, q: ca.SX, sh: ca.SX) -> tuple[ca.SX, ca.SX]:
            lin = self._lin_split(sh) if self.linearised else None
            rho = RHO_UNIT * self.tau_max * w
            nxt = th + u * self.dt
            tau, std = self._torque(th, u, lin)
            r = ca.vertcat(np.sqrt(self.w_var) * self.models.tip_var_sx(nxt),
                           *self._stage_residuals(tau, u, rho))
            g = ca.vertcat(nxt / self.theta_max, *self._torque_rows(tau, std, rho),
                           (self.models.tip_sx(nxt) - q) / TIP_UNIT)
            return r, g

        stage = self._stage_function(build, n, 3, p_lin.numel())
        w = [rho_bar[k * n:(k + 1) * n] for k in range(N)]
        w_index = [list(range(N * n + k * n, N * n + (k + 1) * n)) for k in range(N)]
        q = [target[3 * k:3 * k + 3] for k in range(N)]
        r, g, jr, jg = self._assemble(stage, theta0, v, w, w_index, q, p_lin, 2 * N * n)
        inf = np.inf
        lbx = np.concatenate([-np.ones(N * n), np.zeros(N * n)])
        ubx = np.concatenate([np.ones(N * n), np.full(N * n, inf)])
        lbg = np.tile(np.concatenate([-np.ones(n), -np.ones(n), np.full(n, -inf),
                                      np.zeros(3)]), N)
        ubg = np.tile(np.concatenate([np.ones(n), np.full(n, inf), np.ones(n), np.zeros(3)]), N)
        return LsqProblem(ca.vertcat(v, rho_bar), ca.vertcat(*p_parts), r, g,
                          lbx, ubx, lbg, ubg, jr, jg)

    def parameters(self, theta0: np.ndarray, tip_target: np.ndarray, lin: np.ndarray
                   ) -> np.ndarray:
        """p from θ_0 (n,), the primary's P̃(θ*_1..θ*_N) (N, 3) [m] and lin parameters."""
        return np.concatenate([theta0, np.asarray(tip_target, float).ravel(), lin])

    def solve(self, theta0: np.ndarray, primary: MPCSolution,
              theta_dot0: np.ndarray | None = None, lin: np.ndarray | None = None
              ) -> MPCSolution:
        """Solve eq. 6 from θ_0 (n,) keeping the tip plan of ``primary``; ``lin`` lets the
        caller reuse the primary's linearisation parameters (same state)."""
        N, n = self.N, self.n
        theta0 = np.asarray(theta0, float)
        if lin is None:
            td = np.zeros(n) if theta_dot0 is None else np.asarray(theta_dot0, float)
            lin = self.linearisation_params(theta0, td)
        p = self.parameters(theta0, primary.tip, lin)
        x0 = np.concatenate([(primary.theta_dot / self.vel_max).ravel(),
                             (primary.rho / (RHO_UNIT * self.tau_max)).ravel()])
        lam_x = lam_g = None
        if self._warm is not None:
            lam_x = shift_blocks(self._warm.lam_x, [(N, n), (N, n)])
            lam_g = shift_blocks(self._warm.lam_g, [(N, self.problem.ng // N)])
        res = self.solver.solve(x0, p, lam_x, lam_g)
        if res.success:
            self._warm = res
        sol = self._solution(res, theta0, np.ones(N))
        sol.extra["tip_deviation"] = float(np.max(np.abs(sol.tip - primary.tip)))
        return sol
