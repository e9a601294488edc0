"""Least-squares NLPs over pure SX and the solvers that run them.

An MPC here is the parametric problem

    min_x ½ ‖r(x, p)‖²   s.t.  lbx ≤ x ≤ ubx,  lbg ≤ g(x, p) ≤ ubg,

with r, g SX expressions of the decision vector x and the parameter vector p (reference
and current state), constant bounds. The same symbolic problem feeds

* ``GaussNewtonSQP`` (default): per iteration ONE call of the SX Function
  (x, p) -> (r, ∂r/∂x, g, ∂g/∂x), the Gauss-Newton Hessian H = JᵣᵀJᵣ (no second derivatives
  of the networks, always positive semidefinite and here definite since every variable has
  its own quadratic cost term), one convex QP for the step through a CasADi ``conic``
  (daqp/qrqp/osqp), an optional backtracking on the ℓ1 merit ½‖r‖² + μ ‖viol‖₁, and early
  exit on a small step. With ``max_iterations = 1`` it is a real-time iteration;
* ``NlpsolSolver``: CasADi ``nlpsol`` (``sqpmethod`` with its exact Hessian, ``ipopt``...).

Both accept a primal and dual warm start and return an ``SQPResult``.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import casadi as ca
import numpy as np

from himpc_cli.control.config import SolverConfig


@dataclass
class LsqProblem:
    """min ½‖r(x,p)‖² s.t. bounds; x (nx,1), p (np,1), r (nr,1), g (ng,1) SX; bounds numpy."""

    x: ca.SX
    p: ca.SX
    r: ca.SX
    g: ca.SX
    lbx: np.ndarray
    ubx: np.ndarray
    lbg: np.ndarray
    ubg: np.ndarray
    jr: ca.SX | None = None
    """Optional ∂r/∂x (nr, nx) SX, e.g. assembled stage-wise by the chain rule (cheaper
    than ``casadi.jacobian`` of the whole horizon); must equal it."""
    jg: ca.SX | None = None
    """Optional ∂g/∂x (ng, nx) SX."""

    def __post_init__(self) -> None:
        for name in ("x", "p", "r", "g"):
            if not isinstance(getattr(self, name), ca.SX):
                raise TypeError(f"LsqProblem.{name} must be casadi.SX (pure SX problem)")
        nx, ng = self.x.numel(), self.g.numel()
        for name, size in (("lbx", nx), ("ubx", nx), ("lbg", ng), ("ubg", ng)):
            arr = np.asarray(getattr(self, name), dtype=float).reshape(-1)
            if arr.size != size:
                raise ValueError(f"LsqProblem.{name} needs {size} entries, got {arr.size}")
            setattr(self, name, arr)

    @property
    def nx(self) -> int:
        return int(self.x.numel())

    @property
    def ng(self) -> int:
        return int(self.g.numel())

    @property
    def n_params(self) -> int:
        return int(self.p.numel())

    def nlp(self) -> dict[str, ca.SX]:
        """The problem as an ``nlpsol`` dict {x, p, f = ½ rᵀr, g}."""
        return {"x": self.x, "p": self.p, "f": 0.5 * ca.dot(self.r, self.r), "g": self.g}

    def violation(self, x: np.ndarray, g: np.ndarray) -> float:
        """Largest bound or constraint violation at (x, g(x)) [scaled units]."""
        vx = np.maximum(self.lbx - x, 0.0).max(initial=0.0)
        vx = max(vx, np.maximum(x - self.ubx, 0.0).max(initial=0.0))
        vg = np.maximum(self.lbg - g, 0.0).max(initial=0.0)
        vg = max(vg, np.maximum(g - self.ubg, 0.0).max(initial=0.0))
        return float(max(vx, vg))


@dataclass
class SQPResult:
    """Outcome of one solve."""

    x: np.ndarray
    """Decision vector (nx,)."""
    lam_x: np.ndarray
    """Multipliers of the variable bounds (nx,)."""
    lam_g: np.ndarray
    """Multipliers of the constraints (ng,)."""
    status: str
    """``converged``, ``max_iter`` (acceptable, not converged) or ``failed: <reason>``."""
    iterations: int
    """SQP iterations run."""
    cost: float
    """½‖r‖² at x."""
    violation: float
    """Largest scaled constraint violation at x."""
    solve_time: float
    """Wall time of the solve [s]."""

    @property
    def success(self) -> bool:
        """Whether x may be used (converged or acceptable)."""
        return not self.status.startswith("failed")


class GaussNewtonSQP:
    """Gauss-Newton SQP on an ``LsqProblem`` (see module docstring)."""

    def __init__(self, problem: LsqProblem, cfg: SolverConfig) -> None:
        if cfg.max_iterations < 1:
            raise ValueError("solver.max_iterations must be >= 1")
        self.problem = problem
        self.cfg = cfg
        x, p, r, g = problem.x, problem.p, problem.r, problem.g
        jr = ca.jacobian(r, x) if problem.jr is None else problem.jr
        jg = ca.jacobian(g, x) if problem.jg is None else problem.jg
        opts = {"cse": cfg.cse}
        self.eval_full = ca.Function("lsq_linearise", [x, p], [r, jr, g, jg],
                                     ["x", "p"], ["r", "Jr", "g", "Jg"], opts)
        self.eval_values = ca.Function("lsq_values", [x, p], [r, g], ["x", "p"], ["r", "g"],
                                       opts)
        nx, ng = problem.nx, problem.ng
        # QP data without Python-side matrix conversions: an MX wrapper around the SX
        # Function forms H = JᵣᵀJᵣ and ∇f = Jᵣᵀr in C (sparse products).
        xm, pm = ca.MX.sym("x", nx), ca.MX.sym("p", problem.n_params)
        rm, jrm, gm, jgm = self.eval_full(xm, pm)
        self.qp_data = ca.Function("gn_qp_data", [xm, pm],
                                   [ca.mtimes(jrm.T, jrm), ca.mtimes(jrm.T, rm), gm, jgm,
                                    0.5 * ca.dot(rm, rm)],
                                   ["x", "p"], ["H", "grad", "g", "Jg", "f"])
        h_sp = self.qp_data.sparsity_out(0)
        a_sp = self.qp_data.sparsity_out(3)
        if cfg.qp_solver == "daqp":
            h_sp, a_sp = ca.Sparsity.dense(nx, nx), ca.Sparsity.dense(ng, nx)
        qp_opts: dict = {"error_on_fail": False}
        if cfg.qp_solver == "qrqp":
            qp_opts["print_iter"] = False
            qp_opts["print_header"] = False
        elif cfg.qp_solver == "osqp":
            qp_opts["osqp"] = {"verbose": False, "eps_abs": 1e-8, "eps_rel": 1e-8,
                               "polish": True, "max_iter": 20000}
            qp_opts["warm_start_primal"] = True
            qp_opts["warm_start_dual"] = True
        self.qp = ca.conic("gn_qp", cfg.qp_solver, {"h": h_sp, "a": a_sp}, qp_opts)

    def _merit(self, x: np.ndarray, p: np.ndarray, mu: float) -> tuple[float, float, float]:
        r, g = self.eval_values(x, p)
        r, g = np.asarray(r).ravel(), np.asarray(g).ravel()
        cost = 0.5 * float(r @ r)
        pr = self.problem
        viol = float(np.sum(np.maximum(pr.lbg - g, 0) + np.maximum(g - pr.ubg, 0)))
        return cost + mu * viol, cost, pr.violation(x, g)

    def solve(self, x0: np.ndarray, p: np.ndarray, lam_x0: np.ndarray | None = None,
              lam_g0: np.ndarray | None = None, max_iterations: int | None = None
              ) -> SQPResult:
        """Solve from the initial guess ``x0`` (nx,) with parameters ``p`` (np,)."""
        start = time.perf_counter()
        pr, cfg = self.problem, self.cfg
        x = np.clip(np.asarray(x0, dtype=float).copy(), pr.lbx, pr.ubx)
        p = np.asarray(p, dtype=float)
        lam_x = np.zeros(pr.nx) if lam_x0 is None else np.asarray(lam_x0, float).copy()
        lam_g = np.zeros(pr.ng) if lam_g0 is None else np.asarray(lam_g0, float).copy()
        n_iter = cfg.max_iterations if max_iterations is None else max_iterations
        status, cost, viol, it = "max_iter", float("nan"), float("inf"), 0
        for count in range(1, n_iter + 1):
            it = count
            h, grad_dm, g, jg, f0 = self.qp_data(x, p)
            g = np.asarray(g).ravel()
            grad = np.asarray(grad_dm).ravel()
            f0 = float(f0)
            if not (np.isfinite(f0) and np.all(np.isfinite(g)) and np.all(np.isfinite(grad))):
                status = "failed: non-finite model output"
                break
            sol = self.qp(h=h, g=grad_dm, a=jg, lba=pr.lbg - g, uba=pr.ubg - g,
                          lbx=pr.lbx - x, ubx=pr.ubx - x, lam_x0=lam_x, lam_a0=lam_g)
            d = np.asarray(sol["x"]).ravel()
            if not self.qp.stats().get("success", False) or not np.all(np.isfinite(d)):
                status = f"failed: QP {self.qp.stats().get('return_status', 'failed')}"
                break
            lam_x_qp, lam_g_qp = np.asarray(sol["lam_x"]).ravel(), np.asarray(sol["lam_a"]).ravel()
            alpha = 1.0
            if cfg.line_search:
                mu = 1.1 * float(np.max(np.abs(lam_g_qp), initial=0.0)) + 1e-8
                viol1 = float(np.sum(np.maximum(pr.lbg - g, 0) + np.maximum(g - pr.ubg, 0)))
                phi0 = f0 + mu * viol1
                slope = float(grad @ d) - mu * viol1
                for _ in range(6):
                    phi, cost, viol = self._merit(x + alpha * d, p, mu)
                    if phi <= phi0 + 1e-4 * alpha * min(slope, 0.0) or phi <= phi0 * (1 - 1e-12):
                        break
                    alpha *= 0.5
            x = np.clip(x + alpha * d, pr.lbx, pr.ubx)
            lam_x = (1 - alpha) * lam_x + alpha * lam_x_qp
            lam_g = (1 - alpha) * lam_g + alpha * lam_g_qp
            if not cfg.line_search:
                _, cost, viol = self._merit(x, p, 0.0)
            if alpha * float(np.max(np.abs(d), initial=0.0)) < cfg.step_tolerance and \
                    viol < cfg.constraint_tolerance:
                status = "converged"
                break
        else:
            status = "max_iter"
        if not status.startswith("failed"):
            if not np.isfinite(cost):
                _, cost, viol = self._merit(x, p, 0.0)
            if status == "max_iter" and not viol < cfg.accept_tolerance:
                status = f"failed: constraint violation {viol:.3g} after {it} iterations"
        return SQPResult(x, lam_x, lam_g, status, it, float(cost), float(viol),
                         time.perf_counter() - start)


class NlpsolSolver:
    """CasADi ``nlpsol`` (``method`` = sqpmethod, ipopt, ...) on the same SX problem."""

    def __init__(self, problem: LsqProblem, cfg: SolverConfig) -> None:
        self.problem = problem
        self.cfg = cfg
        opts: dict = {"error_on_fail": False}
        if cfg.method == "ipopt":
            opts.update({"print_time": False, "ipopt": {
                "print_level": cfg.print_level, "sb": "yes", "max_iter": 200,
                "tol": 1e-8, "warm_start_init_point": "yes"}})
        elif cfg.method == "sqpmethod":
            opts.update({"print_time": False, "print_header": False, "print_iteration": False,
                         "print_status": False, "max_iter": cfg.max_iterations,
                         "qpsol": "qrqp", "qpsol_options": {"print_iter": False,
                                                            "print_header": False,
                                                            "error_on_fail": False}})
        self.solver = ca.nlpsol("mpc_nlp", cfg.method, problem.nlp(), opts)

    def solve(self, x0: np.ndarray, p: np.ndarray, lam_x0: np.ndarray | None = None,
              lam_g0: np.ndarray | None = None, max_iterations: int | None = None
              ) -> SQPResult:
        """Solve from ``x0`` with parameters ``p`` (``max_iterations`` is ignored)."""
        del max_iterations
        start = time.perf_counter()
        pr = self.problem
        args = {"x0": x0, "p": p, "lbx": pr.lbx, "ubx": pr.ubx, "lbg": pr.lbg, "ubg": pr.ubg}
        if lam_x0 is not None:
            args["lam_x0"] = lam_x0
        if lam_g0 is not None:
            args["lam_g0"] = lam_g0
        sol = self.solver(**args)
        stats = self.solver.stats()
        x = np.asarray(sol["x"]).ravel()
        g = np.asarray(sol["g"]).ravel()
        viol = pr.violation(x, g)
        ok = bool(stats.get("success", False))
        status = "converged" if ok else ("max_iter" if viol < self.cfg.accept_tolerance
                                         else f"failed: {stats.get('return_status', '?')}")
        return SQPResult(x, np.asarray(sol["lam_x"]).ravel(), np.asarray(sol["lam_g"]).ravel(),
                         status, int(stats.get("iter_count", 0)), float(sol["f"]), viol,
                         time.perf_counter() - start)


def make_solver(problem: LsqProblem, cfg: SolverConfig) -> GaussNewtonSQP | NlpsolSolver:
    """The configured solver for ``problem``."""
    if cfg.method == "gn_sqp":
        return GaussNewtonSQP(problem, cfg)
    if cfg.method in ("sqpmethod", "ipopt"):
        return NlpsolSolver(problem, cfg)
    raise ValueError(f"controller solver.method must be gn_sqp, sqpmethod or ipopt, "
                     f"got {cfg.method!r}")
