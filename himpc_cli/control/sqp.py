"""Least-squares NLPs over pure SX and the solvers that run them.

An MPC here is the parametric problem

    min_x ½ ‖r(x, p)‖²   s.t.  lbx ≤ x ≤ ubx,  lbg ≤ g(x, p) ≤ ubg,

with r, g SX expressions of the decision vector x and the parameter vector p (reference
and current state), constant bounds. The same symbolic problem feeds

* ``GaussNewtonSQP`` (default): per iteration ONE call of the SX Function
  (x, p) -> (r, ∂r/∂x, g, ∂g/∂x) (plus any ``NumericRows`` of r, evaluated in numpy), the
  Gauss-Newton Hessian H = JᵣᵀJᵣ (no second derivatives of the networks, always positive
  semidefinite and here definite since every variable has its own quadratic cost term)
  plus an optional ``curvature``, one convex QP for the step (the ``daqp`` package, or a
  CasADi ``conic`` plugin), a line search or trust region on the ℓ1 merit
  ½‖r‖² + μ ‖viol‖₁, and early exit on a small step. With ``max_iterations = 1`` it is a
  real-time iteration;
* ``NlpsolSolver``: CasADi ``nlpsol`` (``sqpmethod`` with its exact Hessian, ``ipopt``...).

Both accept a primal and dual warm start and return an ``SQPResult``.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

import casadi as ca
import numpy as np

from himpc_cli.control.buffered import BufferedFunction
from himpc_cli.control.config import SolverConfig
from himpc_cli.control.status import SolveStatus


@dataclass(frozen=True)
class NumericRows:
    """Rows of r that ``GaussNewtonSQP`` evaluates numerically instead of through its SX
    Functions: e.g. a network's variance, whose dense covariance products are a few BLAS
    calls in numpy but ~10^5 nodes as SX. They must equal those rows of ``LsqProblem.r``
    (which the nlpsol solvers use)."""

    rows: np.ndarray
    """Indices of the rows in r (m,)."""
    evaluate: Callable[[np.ndarray, np.ndarray, bool], tuple[np.ndarray, np.ndarray | None]]
    """(x, p, jacobian) -> (the rows (m,), their ∂/∂x (m, nx) if ``jacobian`` else None)."""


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
    linear: np.ndarray | None = None
    """Optional constant (nx,) l of a linear cost term: f = ½‖r‖² + lᵀx (e.g. an exact ℓ1
    penalty on non-negative slacks)."""
    curvature: Callable[[np.ndarray, np.ndarray, np.ndarray], np.ndarray] | None = None
    """Optional (x, p, λ_g) -> (nx, nx) array added to the Gauss-Newton Hessian JᵣᵀJᵣ:
    second-order terms Gauss-Newton drops that matter (see ``secondary.py``), assembled
    numerically from per-stage blocks. Ignored by the nlpsol solvers (exact Hessians)."""
    restore: Callable[[np.ndarray, np.ndarray], np.ndarray | None] | None = None
    """Optional (x, p) -> x' or None: a point near x that satisfies the (curved) equality
    constraints again, or None if none is found (e.g. Newton's projection onto a task
    equality). The trust-region globalisation tests the restored trial points (and
    restores the initial guess) instead of second-order corrections."""
    numeric: NumericRows | None = None
    """Optional rows of r evaluated numerically by ``GaussNewtonSQP`` (see ``NumericRows``)."""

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
        f = 0.5 * ca.dot(self.r, self.r)
        if self.linear is not None:
            f = f + ca.dot(ca.DM(self.linear), self.x)
        return {"x": self.x, "p": self.p, "f": f, "g": self.g}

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
    status: SolveStatus
    """How the solve ended (``SolveStatus``: converged, max_iter, line_search_exhausted,
    trust_region_collapsed, qp_failed, non_finite, solver_failed)."""
    iterations: int
    """SQP iterations run."""
    cost: float
    """½‖r‖² at x."""
    violation: float
    """Largest scaled constraint violation at x."""
    solve_time: float
    """Wall time of the solve [s]."""
    kkt: float = float("nan")
    """Scaled KKT (stationarity) residual of the last iteration [-]."""
    detail: str = ""
    """Free text beside ``status`` (the QP or nlpsol solver's return status), never
    matched by any consumer."""

    @property
    def converged(self) -> bool:
        return self.status is SolveStatus.CONVERGED


EXTRAPOLATION_RATIO = 1.25
"""A trust-region step inside the region whose merit decrease exceeds this multiple of
the QP model's prediction is extended by doubling (``solver.trust_extrapolation``) [-]."""
ELASTIC_PRICE = 1e3
"""Price per unit of a slack of the elastic-mode QP (scaled, unit-norm rows), relative to
the largest gradient entry of the scaled QP [-]: above its multipliers, so the step
removes every violation it can (ℓ1 exactness)."""
ELASTIC_CURVATURE = 1e-6
"""Quadratic term on the elastic slacks (the dual active-set QP solver needs H ≻ 0) [-]."""


def _box_excess(x: np.ndarray, lbx: np.ndarray, ubx: np.ndarray) -> float:
    """Largest violation of lbx ≤ x ≤ ubx."""
    return float(max(np.max(x - ubx, initial=0.0), np.max(lbx - x, initial=0.0)))


class GaussNewtonSQP:
    """Gauss-Newton SQP on an ``LsqProblem`` (see module docstring)."""

    def __init__(
        self,
        problem: LsqProblem,
        cfg: SolverConfig,
        compile_function: Callable[[ca.Function], ca.Function] | None = None,
    ) -> None:
        """``compile_function``: makes the per-iteration Functions compiled code
        (``ControlModels.compile_function``); None: interpreted."""
        if cfg.max_iterations < 1:
            raise ValueError("solver.max_iterations must be >= 1")
        self.problem = problem
        self.cfg = cfg
        x, p, r, g = problem.x, problem.p, problem.r, problem.g
        jr = ca.jacobian(r, x) if problem.jr is None else problem.jr
        jg = ca.jacobian(g, x) if problem.jg is None else problem.jg
        if problem.numeric is not None:  # those rows come from problem.numeric instead
            keep = np.setdiff1d(np.arange(r.numel()), problem.numeric.rows).tolist()
            r, jr = r[keep], jr[keep, :]
        opts = {"cse": cfg.cse}
        self.eval_full = ca.Function(
            "lsq_linearise", [x, p], [r, jr, g, jg], ["x", "p"], ["r", "Jr", "g", "Jg"], opts
        )
        compiled = compile_function or (lambda fn: fn)
        self.eval_values = BufferedFunction(
            compiled(ca.Function("lsq_values", [x, p], [r, g], ["x", "p"], ["r", "g"], opts))
        )
        nx, ng = problem.nx, problem.ng
        # QP data without Python-side matrix conversions: an MX wrapper around the SX
        # Function forms H = JᵣᵀJᵣ and ∇f = Jᵣᵀr in C (sparse products).
        xm, pm = ca.MX.sym("x", nx), ca.MX.sym("p", problem.n_params)
        rm, jrm, gm, jgm = self.eval_full(xm, pm)
        lin = ca.DM.zeros(nx) if problem.linear is None else ca.DM(problem.linear)
        self.linear = np.asarray(lin).ravel()
        # numeric data as dense numpy arrays through the zero-copy buffer (the QP solvers
        # here are dense, daqp, or take dense data)
        self.qp_data = BufferedFunction(
            compiled(
                ca.Function(
                    "gn_qp_data",
                    [xm, pm],
                    [
                        ca.mtimes(jrm.T, jrm),
                        ca.mtimes(jrm.T, rm) + lin,
                        gm,
                        jgm,
                        0.5 * ca.dot(rm, rm) + ca.dot(lin, xm),
                    ],
                    ["x", "p"],
                    ["H", "grad", "g", "Jg", "f"],
                )
            )
        )
        self.qp = make_qp_solver(cfg.qp_solver, nx, ng, problem.lbg == problem.ubg)
        self._equality_rows = (problem.lbg == problem.ubg).astype(float)
        """1 for each equality row of g, else 0 (ng,)."""

    def _values(self, x: np.ndarray, p: np.ndarray) -> tuple[float, np.ndarray]:
        """(f = ½‖r‖² + lᵀx, g) at x."""
        r, g = self.eval_values(x, p)
        f = 0.5 * float(r @ r) + float(self.linear @ x)
        if self.problem.numeric is not None:
            r_num, _ = self.problem.numeric.evaluate(x, p, False)
            f += 0.5 * float(r_num @ r_num)
        return f, g.copy()

    def _qp_data(
        self, x: np.ndarray, p: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, float]:
        """(H = JᵣᵀJᵣ, ∇f, g, ∂g/∂x, f) at x, numeric rows included (own copies)."""
        h, grad, g, jg, f0 = (a.copy() for a in self.qp_data(x, p))
        f0 = float(f0[0])
        if self.problem.numeric is not None:
            r_num, j_num = self.problem.numeric.evaluate(x, p, True)
            h += j_num.T @ j_num
            grad += j_num.T @ r_num
            f0 += 0.5 * float(r_num @ r_num)
        return h, grad, g, jg, f0

    @staticmethod
    def _convexified(h: np.ndarray, damping: float) -> np.ndarray:
        """H + δ I with the smallest δ ≥ 0 of the sequence 0, f, 10 f, 100 f, ... (f =
        ``damping`` · max diag H) for which H + δ I − f I is positive definite: the
        curvature terms can make the Hessian indefinite or nearly singular (a flat
        self-motion valley), and the QP must be convex and well conditioned. Cholesky
        tests, not an eigendecomposition: a 100×100 ``eigvalsh`` costs 10-40× more."""
        h = 0.5 * (h + h.T)
        if not np.all(np.isfinite(h)):
            return h  # the QP fails and the solve reports it
        floor = max(float(np.max(np.diag(h), initial=0.0)), 1.0) * damping
        eye = np.eye(h.shape[0])
        delta = 0.0
        while True:
            try:
                np.linalg.cholesky(h + (delta - floor) * eye)
                return h + delta * eye
            except np.linalg.LinAlgError:
                delta = floor if delta == 0.0 else 10.0 * delta

    def _l1_violation(self, g: np.ndarray) -> float:
        pr = self.problem
        return float(np.sum(np.maximum(pr.lbg - g, 0) + np.maximum(g - pr.ubg, 0)))

    def _correction(self, x: np.ndarray, g_trial: np.ndarray, jg: np.ndarray) -> np.ndarray:
        """Second-order correction: the least-norm step that removes, to first order, the
        violation of the rows violated at the trial point (Jacobian of the current x)."""
        pr = self.problem
        target = np.clip(g_trial, pr.lbg, pr.ubg)
        rows = np.flatnonzero(np.abs(g_trial - target) > 0.0)
        if rows.size == 0:
            return np.zeros_like(x)
        a = jg[rows]
        return -a.T @ np.linalg.lstsq(a @ a.T, g_trial[rows] - target[rows], rcond=None)[0]

    def _merit(self, x: np.ndarray, p: np.ndarray, mu: float) -> tuple[float, np.ndarray]:
        """(ℓ1 merit f + μ ‖viol(g)‖₁, g) at x."""
        f, g = self._values(x, p)
        return f + mu * self._l1_violation(g), g

    def _line_search(
        self,
        x: np.ndarray,
        p: np.ndarray,
        d: np.ndarray,
        grad: np.ndarray,
        jg: np.ndarray,
        phi0: float,
        slope: float,
        mu: float,
        lbx: np.ndarray,
        ubx: np.ndarray,
    ) -> tuple[np.ndarray, float] | None:
        """Backtracking on the ℓ1 merit: the full step, its second-order correction, then
        ``line_search_steps`` halvings (Armijo 1e-4); (x_new, α) or None."""
        phi_full, g_full = self._merit(np.clip(x + d, lbx, ubx), p, mu)
        if phi_full <= phi0 + 1e-4 * slope:
            return x + d, 1.0
        x_soc = np.clip(x + d + self._correction(x, g_full, jg), lbx, ubx)
        if self._merit(x_soc, p, mu)[0] <= phi0 + 1e-4 * slope:
            return x_soc, 1.0
        alpha = 0.5
        for _ in range(self.cfg.line_search_steps):
            if (
                self._merit(np.clip(x + alpha * d, lbx, ubx), p, mu)[0]
                <= phi0 + 1e-4 * alpha * slope
            ):
                return x + alpha * d, alpha
            alpha *= 0.5
        return None

    def _qp_step(
        self,
        x: np.ndarray,
        h: np.ndarray,
        grad: np.ndarray,
        g: np.ndarray,
        jg: np.ndarray,
        lbx: np.ndarray,
        ubx: np.ndarray,
        lam_x: np.ndarray,
        lam_g: np.ndarray,
        radius: float,
        elastic: bool = False,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, bool, str]:
        """The QP step d (boxed to ‖d‖∞ ≤ ``radius``; inf = no trust region) and its
        multipliers: (d, λ_g, λ_x, success, QP status); ``elastic`` see
        ``_scaled_qp_step``."""
        lo, hi = lbx - x, ubx - x
        if np.isfinite(radius):
            lo, hi = np.maximum(lo, -radius), np.minimum(hi, radius)
        fixed = hi <= lo
        if not (np.any(fixed) and self.qp.variable_size):
            return self._scaled_qp_step(h, grad, g, jg, lo, hi, lam_x, lam_g, elastic)
        # variables without room (the secondary's held slacks) leave the QP: in the dual
        # active-set solver each would be one more active bound to factor
        free = ~fixed
        d_fixed = lo[fixed]
        grad_free = grad[free] + h[np.ix_(free, fixed)] @ d_fixed
        g_free = g + jg[:, fixed] @ d_fixed
        d_part, lam_g_qp, lam_x_part, ok, status = self._scaled_qp_step(
            h[np.ix_(free, free)],
            grad_free,
            g_free,
            jg[:, free],
            lo[free],
            hi[free],
            lam_x[free],
            lam_g,
            elastic,
        )
        d = np.empty_like(x)
        d[free], d[fixed] = d_part, d_fixed
        lam_x_qp = np.zeros_like(x)
        lam_x_qp[free] = lam_x_part
        if ok:  # the fixed ones' bound multipliers from stationarity, Hd + ∇f + Jᵍᵀλ_g + λ_x = 0
            lam_x_qp[fixed] = -(h[fixed] @ d + grad[fixed] + jg[:, fixed].T @ lam_g_qp)
        return d, lam_g_qp, lam_x_qp, ok, status

    def _scaled_qp_step(
        self,
        h: np.ndarray,
        grad: np.ndarray,
        g: np.ndarray,
        jg: np.ndarray,
        lo: np.ndarray,
        hi: np.ndarray,
        lam_x: np.ndarray,
        lam_g: np.ndarray,
        elastic: bool = False,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, bool, str]:
        """The QP min ½dᵀHd + ∇fᵀd s.t. lbg ≤ g + J d ≤ ubg, lo ≤ d ≤ hi on scaled data:
        (d, λ_g, λ_x, success, status); ``elastic``: an infeasible QP is solved again in
        elastic mode (``_elastic_qp``), whose step may leave linearised rows violated."""
        pr = self.problem
        # Jacobi scaling d = D y (D = diag(H)^-1/2, unit Hessian diagonal) and rows of the
        # scaled constraint matrix normalised: off the data the variance cost reaches 1e15
        # beside O(1) terms, and the dual active-set solver's absolute primal tolerance
        # then let steps break their equality rows by 0.1 mm while reporting success
        diag = np.abs(np.diag(h))
        floor = 1e-12 * max(float(np.max(diag, initial=0.0)), 1e-300)
        dsc = 1.0 / np.sqrt(np.maximum(diag, floor))
        a_scaled = jg * dsc[None, :]
        rows = np.linalg.norm(a_scaled, axis=1)
        rows[rows == 0.0] = 1.0
        lba, uba = pr.lbg - g, pr.ubg - g
        data = {
            "h": h * dsc[:, None] * dsc[None, :],
            "g": grad * dsc,
            "a": a_scaled / rows[:, None],
            "lba": lba / rows,
            "uba": uba / rows,
            "lbx": lo / dsc,
            "ubx": hi / dsc,
        }
        y, lam_a, lam_y, success, status = self.qp(data, lam_x * dsc, lam_g * rows)
        if not success and (np.any(lam_x) or np.any(lam_g)):
            # a warm-started active set can cycle (daqp -2) where a cold start does not
            y, lam_a, lam_y, success, status = self.qp(data)
        if not success and np.any(self._equality_rows):
            # daqp can declare a feasible QP with exact equality rows infeasible (-1; e.g.
            # the secondary's from the primary's plan, where d = 0 is feasible and the
            # task Jacobian has full rank): the equalities relaxed to a band of a
            # tenth of the constraint tolerance are solved, and the step still meets
            # them to the tolerance (the check below)
            band = 0.1 * self.cfg.constraint_tolerance * self._equality_rows / rows
            y, lam_a, lam_y, success, status = self.qp(
                {**data, "lba": data["lba"] - band, "uba": data["uba"] + band}, banded=True
            )
        if not success and elastic and self.qp.elastic:
            y, lam_a, lam_y, success, status = self._elastic_qp(data, status)
        else:
            elastic = False
        d = y * dsc
        lam_x_qp = lam_y / dsc
        lam_g_qp = lam_a / rows
        ok = success and bool(np.all(np.isfinite(d)))
        if ok and not elastic:
            lin = jg @ d
            slip = max(
                float(np.max(lba - lin, initial=0.0)),
                float(np.max(lin - uba, initial=0.0)),
                _box_excess(d, lo, hi),
            )
            if slip > self.cfg.constraint_tolerance:
                ok, status = False, f"step breaks its linearised constraints by {slip:.2g}"
        return d, lam_g_qp, lam_x_qp, ok, status

    def _elastic_qp(
        self, data: QPData, status: str
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, bool, str]:
        """The QP in elastic mode (Sℓ1QP) after ``data`` was found infeasible: the rows
        violated at y = 0 and the equality rows get slacks t ≥ 0 at the exact-penalty
        price ``ELASTIC_PRICE`` (relative to the gradient) per unit of scaled row, so
        y = 0 is feasible and the step reduces the linearised ℓ1 violation as far as the
        other rows and the box allow (the merit the SQP globalises on is the same ℓ1
        penalty). The slacks carry a tiny quadratic term: the dual active-set solver
        needs H ≻ 0. Written out here because DAQP's own soft rows (sense 8) are a
        quadratic penalty, which can leave even a one-row elastic QP infeasible.
        (y, λ_a, λ_y, success, status) of the
        original variables and rows."""
        nv, lba, uba = data["h"].shape[0], data["lba"], data["uba"]
        equality = self._equality_rows > 0
        low = np.flatnonzero(equality | (lba > 0.0))  # rows with +t: a y + t >= lba
        up = np.flatnonzero(equality | (uba < 0.0))  # rows with -t: a y - t <= uba
        nt = low.size + up.size
        columns = np.zeros((lba.size, nt))
        columns[low, np.arange(low.size)] = 1.0
        columns[up, low.size + np.arange(up.size)] = -1.0
        h = np.zeros((nv + nt, nv + nt))
        h[:nv, :nv] = data["h"]
        h[nv:, nv:] = ELASTIC_CURVATURE * np.eye(nt)
        price = ELASTIC_PRICE * max(1.0, float(np.max(np.abs(data["g"]), initial=0.0)))
        elastic = {
            "h": h,
            "g": np.concatenate([data["g"], np.full(nt, price)]),
            "a": np.hstack([data["a"], columns]),
            "lba": lba,
            "uba": uba,
            "lbx": np.concatenate([data["lbx"], np.zeros(nt)]),
            "ubx": np.concatenate([data["ubx"], np.full(nt, np.inf)]),
        }
        z, lam_a, lam_z, success, elastic_status = self.qp(elastic)
        if not success:
            return z[:nv], lam_a, lam_z[:nv], False, f"{status}; elastic {elastic_status}"
        return z[:nv], lam_a, lam_z[:nv], True, f"elastic after {status}"

    def solve(
        self,
        x0: np.ndarray,
        p: np.ndarray,
        lam_x0: np.ndarray | None = None,
        lam_g0: np.ndarray | None = None,
        max_iterations: int | None = None,
        trace: list | None = None,
        ubx: np.ndarray | None = None,
        lbx: np.ndarray | None = None,
    ) -> SQPResult:
        """Solve from the initial guess ``x0`` (nx,) with parameters ``p`` (np,).

        Each iteration: QP for the step d; converged when the scaled KKT residual, the QP
        model's predicted cost decrease −(∇fᵀd + ½ dᵀHd) relative to max(1, f) (the Newton
        decrement: ½ ‖∇L‖² in the H⁻¹ norm, invariant to the scaling of the variables), and
        the constraint violation are below the tolerances (and a trust region, if any, does
        not bind the step). Otherwise the step is globalised on the ℓ1 merit
        f + μ ‖viol‖₁ (μ non-decreasing, ≥ 1.1 max |λ|), by ``cfg.globalisation``:

        * ``line_search``: backtracking, with a second-order correction of the full step
          first (the task equality is curved: a plain step leaves it, the Maratos
          effect); if no trial point decreases the merit sufficiently, the iterate is
          kept and the status is ``LINE_SEARCH_EXHAUSTED``;
        * ``trust_region``: the QP step is boxed to ‖d‖∞ ≤ Δ and accepted (or its
          second-order correction) when the merit's actual decrease is at least 0.1 of
          the decrease the QP model predicts (−∇fᵀd − ½dᵀHd + μ ‖viol‖₁); Δ doubles
          after a very good binding step and shrinks to ¼ ‖d‖∞ after a rejected one,
          and the solve ends ``TRUST_REGION_COLLAPSED`` when Δ < ``trust_radius_min``. A
          boxed QP without a feasible step is replaced by the step of the whole box
          (it restores feasibility) and, once such a step was rejected, by the boxed
          elastic step.

        A QP with no step that meets its linearised constraints is solved in elastic mode
        (``_elastic_qp``: ℓ1 slacks on the violated rows, the merit's kind of penalty),
        so the step reduces the violation as far as it can instead of the solve failing;
        the predicted merit decrease then counts the linearised violation the step leaves
        (μ (‖viol‖₁ − ‖viol_lin(d)‖₁)).

        ``trace`` (a list) receives one dict per iteration; ``lbx``/``ubx`` (nx,) replace
        the problem's variable bounds for this solve.
        """
        start = time.perf_counter()
        pr, cfg = self.problem, self.cfg
        trust = cfg.globalisation == "trust_region"
        if not trust and cfg.globalisation != "line_search":
            raise ValueError(
                f"solver.globalisation must be line_search or trust_region, "
                f"got {cfg.globalisation!r}"
            )
        lbx = pr.lbx if lbx is None else np.asarray(lbx, float)
        ubx = pr.ubx if ubx is None else np.asarray(ubx, float)
        x = np.clip(np.asarray(x0, dtype=float).copy(), lbx, ubx)
        p = np.asarray(p, dtype=float)
        if trust and pr.restore is not None:
            restored = pr.restore(x, p)
            if restored is not None:
                x = np.clip(restored, lbx, ubx)
        lam_x = np.zeros(pr.nx) if lam_x0 is None else np.asarray(lam_x0, float).copy()
        lam_g = np.zeros(pr.ng) if lam_g0 is None else np.asarray(lam_g0, float).copy()
        n_iter = cfg.max_iterations if max_iterations is None else max_iterations
        n_limit = n_iter + (cfg.extra_iterations_infeasible if max_iterations is None else 0)
        status, detail, it, mu, kkt = SolveStatus.MAX_ITER, "", 0, 0.0, float("inf")
        damping = cfg.damping
        radius = float(cfg.trust_radius) if trust else np.inf
        # cost and violation at the returned x: a converged solve has them from its last
        # QP data (x unchanged since), any other solve evaluates them at the end
        cost, viol = float("nan"), float("nan")
        data = None  # the QP data at x, kept while a trust-region step is rejected
        restoring_rejected = False
        for count in range(1, n_limit + 1):
            if count > n_iter:  # past the budget only while the iterate is infeasible
                cost, g = self._values(x, p)
                viol = max(pr.violation(x, g), _box_excess(x, lbx, ubx))
                if viol <= cfg.constraint_tolerance:
                    break
                cost = float("nan")
            it = count
            if data is None:
                h, grad, g, jg, f0 = self._qp_data(x, p)
                if pr.curvature is not None:
                    h = self._convexified(h + pr.curvature(x, p, lam_g), damping)
                data = (h, grad, g, jg, f0)
            h, grad, g, jg, f0 = data
            if not (np.isfinite(f0) and np.all(np.isfinite(g)) and np.all(np.isfinite(grad))):
                status = SolveStatus.NON_FINITE
                break
            d, lam_g_qp, lam_x_qp, ok, qp_status = self._qp_step(
                x, h, grad, g, jg, lbx, ubx, lam_x, lam_g, radius
            )
            unboxed = False
            if not ok and np.isfinite(radius) and not restoring_rejected:
                # the boxed linearised constraints can be infeasible off the feasible set:
                # the step of the whole box restores feasibility first
                d, lam_g_qp, lam_x_qp, ok, qp_status = self._qp_step(
                    x, h, grad, g, jg, lbx, ubx, lam_x, lam_g, np.inf
                )
                unboxed = ok
            if not ok:
                # no step meets the linearised constraints (a violated iterate, a rank-
                # deficient task Jacobian, a restoring step the merit rejected): the
                # elastic step that reduces their violation within the region
                d, lam_g_qp, lam_x_qp, ok, qp_status = self._qp_step(
                    x, h, grad, g, jg, lbx, ubx, lam_x, lam_g, radius, elastic=True
                )
            if not ok:
                status, detail = SolveStatus.QP_FAILED, qp_status
                break
            # the ℓ1 violation of the linearised constraints after the step: an elastic
            # step's own; any other step meets them within the tolerance (checked in
            # ``_scaled_qp_step``), and its QP's round-off there (~1e-6 on the task rows)
            # times μ (huge where the variance cost is steep) must not make the predicted
            # merit decrease negative, else every such step is rejected until the trust
            # region collapses short of convergence
            viol_after = self._l1_violation(g + jg @ d) if qp_status.startswith("elastic") else 0.0
            # Newton decrement of the QP model (the predicted decrease of the cost, the
            # affine-invariant measure of stationarity, half the squared ‖∇L‖ in the
            # H⁻¹ norm), relative to the cost: the KKT measure of this solver
            decrease = -float(grad @ d) - 0.5 * float(d @ (h @ d))
            kkt = max(0.0, decrease) / max(1.0, f0)
            viol = max(pr.violation(x, g), _box_excess(x, lbx, ubx))
            step = float(np.max(np.abs(d), initial=0.0))
            binding = step >= 0.999 * radius
            entry = {"iteration": count, "cost": f0, "violation": viol, "kkt": kkt, "step": step}
            if trust:
                entry["radius"] = radius
            if trace is not None:
                trace.append(entry)
            if binding and viol <= cfg.constraint_tolerance and kkt <= cfg.kkt_tolerance:
                # a small decrease inside a binding trust region may only mean a small
                # region: judge stationarity on the step of the whole box
                d_box, lam_g_box, lam_x_box, ok_box, _ = self._qp_step(
                    x, h, grad, g, jg, lbx, ubx, lam_x, lam_g, np.inf
                )
                if ok_box:
                    decrease_box = -float(grad @ d_box) - 0.5 * float(d_box @ (h @ d_box))
                    kkt = max(0.0, decrease_box) / max(1.0, f0)
                    entry.update(kkt=kkt)
                    if kkt <= cfg.kkt_tolerance:
                        d, lam_g_qp, lam_x_qp = d_box, lam_g_box, lam_x_box
                        step = float(np.max(np.abs(d), initial=0.0))
                        binding = False
                        entry.update(step=step)
                    # else: not stationary, and the boxed step is tried (the whole box's
                    # step would be rejected again and again as the region shrinks)
            if viol <= cfg.constraint_tolerance and (
                step <= cfg.step_tolerance or (kkt <= cfg.kkt_tolerance and not binding)
            ):
                lam_x, lam_g, cost = lam_x_qp, lam_g_qp, f0
                status = SolveStatus.CONVERGED
                break
            if not trust and not cfg.line_search:
                x = np.clip(x + d, lbx, ubx)
                lam_x, lam_g, data = lam_x_qp, lam_g_qp, None
                continue
            mu = max(mu, 1.1 * float(np.max(np.abs(lam_g_qp), initial=0.0)) + 1e-8)
            viol1 = self._l1_violation(g)
            phi0 = f0 + mu * viol1
            if trust:
                accepted, ratio = self._trust_region_trial(
                    x, p, d, jg, phi0, max(decrease, 0.0) + mu * (viol1 - viol_after), mu, lbx, ubx
                )
                entry["ratio"] = ratio
                if accepted is None:
                    entry["alpha"] = 0.0
                    # the only step that met the linearised constraints is rejected,
                    # and a smaller region has none: elastic steps from here on (the
                    # same QP would repeat)
                    restoring_rejected = restoring_rejected or unboxed
                    radius = 0.25 * min(step, radius)
                    if radius < cfg.trust_radius_min:
                        status = SolveStatus.TRUST_REGION_COLLAPSED
                        break
                    continue
                if ratio > 0.75 and binding:
                    radius *= 2.0
                alpha = 1.0
                if ratio > EXTRAPOLATION_RATIO and not binding and cfg.trust_extrapolation:
                    accepted, entry["extrapolation"] = self._extrapolated(
                        x, p, d, accepted, mu, radius, cfg.trust_extrapolation, lbx, ubx
                    )
                x = np.clip(accepted, lbx, ubx)
            else:
                slope = min(float(grad @ d) - mu * (viol1 - viol_after), 0.0)
                searched = self._line_search(x, p, d, grad, jg, phi0, slope, mu, lbx, ubx)
                if searched is None:
                    status = SolveStatus.LINE_SEARCH_EXHAUSTED
                    entry["alpha"] = 0.0
                    break
                x_new, alpha = searched
                # Levenberg-Marquardt-style trust: a step that had to be cut means the
                # model was too flat; damp the next one more, relax again after full steps
                damping = (
                    min(1.0, damping * 10.0) if alpha < 1.0 else max(cfg.damping, damping / 10.0)
                )
                x = np.clip(x_new, lbx, ubx)
            entry["alpha"] = alpha
            lam_x = (1 - alpha) * lam_x + alpha * lam_x_qp
            lam_g = (1 - alpha) * lam_g + alpha * lam_g_qp
            data = None
        if status is not SolveStatus.CONVERGED and not np.isfinite(cost):
            cost, g = self._values(x, p)
            viol = max(pr.violation(x, g), _box_excess(x, lbx, ubx))
        elapsed = time.perf_counter() - start
        return SQPResult(
            x, lam_x, lam_g, status, it, float(cost), float(viol), elapsed, kkt, detail
        )

    def _extrapolated(
        self,
        x: np.ndarray,
        p: np.ndarray,
        d: np.ndarray,
        accepted: np.ndarray,
        mu: float,
        radius: float,
        doublings: int,
        lbx: np.ndarray,
        ubx: np.ndarray,
    ) -> tuple[np.ndarray, float]:
        """(point, factor): the accepted full step's point ``accepted`` of x + d, or the
        point of x + 2d, x + 4d, ... (at most ``doublings`` times, ‖·‖∞ within
        ``radius``, each restored onto the problem's equality like the full step) with
        the lowest ℓ1 merit, found by doubling while the merit keeps decreasing; factor
        is the multiple of d taken (1 for the step itself).

        Called when the merit's actual decrease exceeded ``EXTRAPOLATION_RATIO`` times
        the decrease the QP model predicted for a step inside the region: the model's
        (convexified, Gauss-Newton) curvature along d is larger than the function's, its
        minimiser lies short of the function's and the iterates creep along d (a
        self-motion valley of the variance cost) at a linear rate."""
        restore = self.problem.restore
        best, best_phi, factor = accepted, self._merit(accepted, p, mu)[0], 1.0
        step = float(np.max(np.abs(d), initial=0.0))
        for _ in range(int(doublings)):
            if 2.0 * factor * step > radius:
                break
            trial = np.clip(x + 2.0 * factor * d, lbx, ubx)
            if restore is not None:
                trial = restore(trial, p)
                if trial is None:
                    break
                trial = np.clip(trial, lbx, ubx)
            phi = self._merit(trial, p, mu)[0]
            if not (np.isfinite(phi) and phi < best_phi):
                break
            best, best_phi, factor = trial, phi, 2.0 * factor
        return best, factor

    def _trust_region_trial(
        self,
        x: np.ndarray,
        p: np.ndarray,
        d: np.ndarray,
        jg: np.ndarray,
        phi0: float,
        predicted: float,
        mu: float,
        lbx: np.ndarray,
        ubx: np.ndarray,
    ) -> tuple[np.ndarray | None, float]:
        """Ratio test of the step d (then of its second-order correction): (the accepted
        point or None, actual/predicted merit decrease of the last trial)."""
        if predicted <= 0.0:
            return None, 0.0
        restore = self.problem.restore
        if restore is not None:
            x_full = restore(np.clip(x + d, lbx, ubx), p)
            if x_full is None:
                return None, float("-inf")
            x_full = np.clip(x_full, lbx, ubx)
            ratio = (phi0 - self._merit(x_full, p, mu)[0]) / predicted
            if np.isfinite(ratio) and ratio >= 0.1:
                return x_full, float(ratio)
            return None, float(ratio) if np.isfinite(ratio) else float("-inf")
        x_full = np.clip(x + d, lbx, ubx)
        phi_full, g_full = self._merit(x_full, p, mu)
        ratio = (phi0 - phi_full) / predicted
        if np.isfinite(ratio) and ratio >= 0.1:
            return x_full, float(ratio)
        x_soc = np.clip(x + d + self._correction(x, g_full, jg), lbx, ubx)
        ratio_soc = (phi0 - self._merit(x_soc, p, mu)[0]) / predicted
        if np.isfinite(ratio_soc) and ratio_soc >= 0.1:
            return x_soc, float(ratio_soc)
        return None, float(ratio) if np.isfinite(ratio) else float("-inf")


QPData = dict[str, np.ndarray]
"""A dense QP min ½ yᵀHy + gᵀy s.t. lba ≤ A y ≤ uba, lbx ≤ y ≤ ubx: keys h, g, a, lba, uba,
lbx, ubx."""


class DaqpQP:
    """DAQP (dual active set, dense) through its own Python package: faster than CasADi's
    bundled daqp plugin on these QPs (no conversion through CasADi's matrix types), and
    it takes the previous step's multipliers as a warm start of the active set
    (``dual_start``). Equality rows are passed as such (sense 5)."""

    _INF = 1e30
    _EQUALITY = 5
    variable_size = True
    """Takes QPs of any number of variables (the SQP drops the fixed ones)."""
    elastic = True
    """Solves the SQP's elastic-mode QPs (more variables than the problem's)."""

    def __init__(self, nx: int, ng: int, equality_rows: np.ndarray) -> None:
        import daqp  # noqa: PLC0415 - the QP backend is chosen by config

        self._solve = daqp.solve
        self._row_sense = np.zeros(ng, dtype=np.intc)
        self._row_sense[np.asarray(equality_rows, bool)] = self._EQUALITY
        del nx  # any number of variables: the SQP passes the QP without its fixed ones

    def __call__(
        self,
        data: QPData,
        lam_x0: np.ndarray | None = None,
        lam_a0: np.ndarray | None = None,
        banded: bool = False,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, bool, str]:
        """(y, λ_a, λ_y, success, status) of ``data``; ``banded``: its equality rows were
        relaxed to a band and are passed as inequalities."""
        upper = np.minimum(np.concatenate([data["ubx"], data["uba"]]), self._INF)
        lower = np.maximum(np.concatenate([data["lbx"], data["lba"]]), -self._INF)
        nx = data["h"].shape[0]
        sense = np.zeros(nx + self._row_sense.size, dtype=np.intc)
        if not banded:
            sense[nx:] = self._row_sense
        start = None
        if lam_x0 is not None and lam_a0 is not None and (np.any(lam_x0) or np.any(lam_a0)):
            start = np.concatenate([lam_x0, lam_a0])
        y, _, flag, info = self._solve(
            np.ascontiguousarray(data["h"]),
            np.ascontiguousarray(data["g"]),
            np.ascontiguousarray(data["a"]),
            upper,
            lower,
            sense,
            dual_start=start,
        )
        lam = np.asarray(info["lam"], float)
        return np.asarray(y, float), lam[nx:], lam[:nx], flag == 1, f"daqp {flag}"


class ConicQP:
    """A CasADi ``conic`` plugin (qrqp, osqp, proxqp, or CasADi's own ``daqp`` build as
    ``casadi_daqp``) on the dense QP, through the zero-copy buffer."""

    variable_size = False
    """Built for nx variables: fixed variables stay in the QP as equal bounds."""
    elastic = False
    """Built for nx variables: an infeasible QP stays a failed step."""

    def __init__(self, plugin: str, nx: int, ng: int) -> None:
        opts: dict = {"error_on_fail": False}
        if plugin == "qrqp":
            opts["print_iter"] = False
            opts["print_header"] = False
        elif plugin == "osqp":
            opts["osqp"] = {
                "verbose": False,
                "eps_abs": 1e-8,
                "eps_rel": 1e-8,
                "polish": True,
                "max_iter": 20000,
            }
            opts["warm_start_primal"] = True
            opts["warm_start_dual"] = True
        name = "daqp" if plugin == "casadi_daqp" else plugin
        sparsity = {"h": ca.Sparsity.dense(nx, nx), "a": ca.Sparsity.dense(ng, nx)}
        self._qp = BufferedFunction(ca.conic("gn_qp", name, sparsity, opts))

    def __call__(
        self,
        data: QPData,
        lam_x0: np.ndarray | None = None,
        lam_a0: np.ndarray | None = None,
        banded: bool = False,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, bool, str]:
        """(y, λ_a, λ_y, success, status) of ``data`` (``banded`` is implied by the data)."""
        del banded
        warm = {} if lam_x0 is None else {"lam_x0": lam_x0, "lam_a0": lam_a0}
        y, _, lam_a, lam_y = (a.copy() for a in self._qp(**data, **warm))
        stats = self._qp.stats()
        return (
            y,
            lam_a,
            lam_y,
            bool(stats.get("success", False)),
            str(stats.get("return_status", "failed")),
        )


def make_qp_solver(name: str, nx: int, ng: int, equality_rows: np.ndarray) -> DaqpQP | ConicQP:
    """The QP solver ``name`` (``SolverConfig.qp_solver``) for nx variables, ng rows."""
    if name == "daqp":
        return DaqpQP(nx, ng, equality_rows)
    return ConicQP(name, nx, ng)


class NlpsolSolver:
    """CasADi ``nlpsol`` (``method`` = sqpmethod, ipopt, ...) on the same SX problem."""

    def __init__(self, problem: LsqProblem, cfg: SolverConfig) -> None:
        self.problem = problem
        self.cfg = cfg
        opts: dict = {"error_on_fail": False}
        if cfg.method == "ipopt":
            opts.update(
                {
                    "print_time": False,
                    "ipopt": {
                        "print_level": cfg.print_level,
                        "sb": "yes",
                        "max_iter": 200,
                        "tol": 1e-8,
                        "warm_start_init_point": "yes",
                        # bounds held exactly: a large linear slack penalty would turn IPOPT's
                        # default bound relaxation (1e-8) into a visible cost difference
                        "bound_relax_factor": 0.0,
                    },
                }
            )
        elif cfg.method == "sqpmethod":
            opts.update(
                {
                    "print_time": False,
                    "print_header": False,
                    "print_iteration": False,
                    "print_status": False,
                    "max_iter": cfg.max_iterations,
                    "qpsol": "qrqp",
                    "qpsol_options": {
                        "print_iter": False,
                        "print_header": False,
                        "error_on_fail": False,
                    },
                }
            )
        self.solver = ca.nlpsol("mpc_nlp", cfg.method, problem.nlp(), opts)

    def solve(
        self,
        x0: np.ndarray,
        p: np.ndarray,
        lam_x0: np.ndarray | None = None,
        lam_g0: np.ndarray | None = None,
        max_iterations: int | None = None,
        trace: list | None = None,
        ubx: np.ndarray | None = None,
        lbx: np.ndarray | None = None,
    ) -> SQPResult:
        """Solve from ``x0`` with parameters ``p`` (``max_iterations`` and ``trace`` are
        ignored; ``lbx``/``ubx`` replace the variable bounds)."""
        del max_iterations, trace
        start = time.perf_counter()
        pr = self.problem
        ubx = pr.ubx if ubx is None else np.asarray(ubx, float)
        lbx = pr.lbx if lbx is None else np.asarray(lbx, float)
        args = {"x0": x0, "p": p, "lbx": lbx, "ubx": ubx, "lbg": pr.lbg, "ubg": pr.ubg}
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
        return SQPResult(
            x,
            np.asarray(sol["lam_x"]).ravel(),
            np.asarray(sol["lam_g"]).ravel(),
            SolveStatus.CONVERGED if ok else SolveStatus.SOLVER_FAILED,
            int(stats.get("iter_count", 0)),
            float(sol["f"]),
            viol,
            time.perf_counter() - start,
            detail="" if ok else str(stats.get("return_status", "?")),
        )


def make_solver(
    problem: LsqProblem,
    cfg: SolverConfig,
    compile_function: Callable[[ca.Function], ca.Function] | None = None,
) -> GaussNewtonSQP | NlpsolSolver:
    """The configured solver for ``problem`` (``compile_function``: see
    ``GaussNewtonSQP``; the nlpsol solvers stay interpreted)."""
    if cfg.method == "gn_sqp":
        return GaussNewtonSQP(problem, cfg, compile_function)
    if cfg.method in ("sqpmethod", "ipopt"):
        return NlpsolSolver(problem, cfg)
    raise ValueError(
        f"controller solver.method must be gn_sqp, sqpmethod or ipopt, got {cfg.method!r}"
    )
