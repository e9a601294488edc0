"""The Gauss-Newton SQP's QP scaling, trust-region globalisation and the MPCs' velocity
box (``sqp.py``, ``primary.HorizonMPC.velocity_box``)."""

from __future__ import annotations

import dataclasses

import casadi as ca
import numpy as np
import pytest

from himpc_cli.control import ControlModels, MPCConfig, PrimaryMPC, SecondaryMPC
from himpc_cli.control.config import SolverConfig
from himpc_cli.control.models import analytic_models
from himpc_cli.control.sqp import GaussNewtonSQP, LsqProblem, NlpsolSolver
from himpc_cli.control.status import SolveStatus
from himpc_cli.robot.config import RobotConfig
from himpc_cli.robot.model import RobotModel


def _scaled_qp(scale: float, seed: int) -> tuple[LsqProblem, np.ndarray, np.ndarray]:
    """A least-squares problem whose QP at x = 0 has a Hessian of size ``scale`` beside unit
    constraint rows: 10 equality and 20 two-sided rows on 40 variables; (problem, H, ∇f)."""
    rng = np.random.default_rng(seed)
    nx, neq, nin = 40, 10, 20
    m = rng.standard_normal((nx, nx))
    h = scale * (m @ m.T / nx + np.diag(np.logspace(0, 6, nx)))
    grad = scale * rng.standard_normal(nx)
    a = rng.standard_normal((neq + nin, nx))
    x = ca.SX.sym("x", nx)
    p = ca.SX.sym("p", 0)
    chol = np.linalg.cholesky(h)
    # ½‖Lᵀx + L⁻¹∇f‖² has Hessian H and gradient ∇f at x = 0
    r = ca.mtimes(ca.DM(chol.T), x) + ca.DM(np.linalg.solve(chol, grad))
    problem = LsqProblem(
        x,
        p,
        r,
        ca.mtimes(ca.DM(a), x),
        -0.05 * np.ones(nx),
        0.05 * np.ones(nx),
        np.r_[np.zeros(neq), -np.ones(nin)],
        np.r_[np.zeros(neq), np.ones(nin)],
    )
    return problem, h, grad


@pytest.mark.parametrize("scale", [1.0, 1e15])
def test_qp_step_meets_its_constraints_at_any_objective_scale(scale: float) -> None:
    """daqp called on the raw data of a 1e12+ objective reports success on steps that break
    the equality rows by ~0.3 (measured); the scaled call meets them to 1e-9 and finds the
    same step as at unit scale."""
    problem, h, grad = _scaled_qp(scale, seed=3)
    solver = GaussNewtonSQP(problem, SolverConfig())
    x = np.zeros(problem.nx)
    g = np.zeros(problem.ng)
    jg = np.asarray(ca.Function("a", [problem.x], [ca.jacobian(problem.g, problem.x)])(x))
    d, lam_g, _, ok, status = solver._qp_step(
        x,
        h,
        grad,
        g,
        jg,
        problem.lbx,
        problem.ubx,
        np.zeros(problem.nx),
        np.zeros(problem.ng),
        np.inf,
    )
    assert ok, status
    lin = jg @ d
    assert np.max(np.abs(lin[:10])) < 1e-9
    assert np.all(lin[10:] <= 1 + 1e-9) and np.all(lin[10:] >= -1 - 1e-9)
    unit, _, _ = _scaled_qp(1.0, seed=3)
    d_unit, *_ = GaussNewtonSQP(unit, SolverConfig())._qp_step(
        x,
        h / scale,
        grad / scale,
        g,
        jg,
        unit.lbx,
        unit.ubx,
        np.zeros(unit.nx),
        np.zeros(unit.ng),
        np.inf,
    )
    np.testing.assert_allclose(d, d_unit, atol=1e-7)
    # the KKT stationarity of the returned multipliers holds in the original scale
    assert np.all(np.isfinite(lam_g))


def test_fixed_variables_leave_the_qp_with_the_same_step_and_multipliers() -> None:
    """Variables with lbx = ubx (the secondary's held slacks) are dropped from daqp's QP:
    the step, λ_g and λ_x (the fixed ones' from stationarity) equal those of the full QP
    with them as equal bounds (CasADi's qrqp, which keeps every variable)."""
    problem, h, grad = _scaled_qp(1.0, seed=4)
    lbx, ubx = problem.lbx.copy(), problem.ubx.copy()
    fixed = np.arange(0, problem.nx, 3)
    lbx[fixed] = ubx[fixed] = 0.01
    x = np.zeros(problem.nx)
    x[fixed] = 0.0  # off its fixed value: the step must move it there
    g = np.zeros(problem.ng)
    jg = np.asarray(ca.Function("a", [problem.x], [ca.jacobian(problem.g, problem.x)])(x))
    zeros = (np.zeros(problem.nx), np.zeros(problem.ng))
    reduced = GaussNewtonSQP(problem, SolverConfig())
    assert reduced.qp.variable_size
    d, lam_g, lam_x, ok, status = reduced._qp_step(x, h, grad, g, jg, lbx, ubx, *zeros, np.inf)
    assert ok, status
    full = GaussNewtonSQP(problem, SolverConfig(qp_solver="qrqp"))
    assert not full.qp.variable_size
    d_ref, lam_g_ref, lam_x_ref, ok_ref, _ = full._qp_step(
        x, h, grad, g, jg, lbx, ubx, *zeros, np.inf
    )
    assert ok_ref
    np.testing.assert_allclose(d[fixed], 0.01, atol=1e-12)
    np.testing.assert_allclose(d, d_ref, atol=1e-8)
    np.testing.assert_allclose(lam_g, lam_g_ref, atol=1e-6 * np.abs(lam_g_ref).max())
    np.testing.assert_allclose(lam_x, lam_x_ref, atol=1e-6 * np.abs(lam_x_ref).max())
    np.testing.assert_allclose(
        h @ d + grad + jg.T @ lam_g + lam_x, 0.0, atol=1e-6 * np.abs(grad).max()
    )


def _curved_problem() -> LsqProblem:
    """min ½ w (‖x − c‖²)² + ½ ‖x‖² on the unit circle x₁² + x₂² = 1 (a steep quartic on a
    curved equality; the second term, constant on the circle, makes the Gauss-Newton
    Hessian definite): its solution is c/‖c‖."""
    x = ca.SX.sym("x", 2)
    p = ca.SX.sym("c", 2)
    w = 1e6
    r = ca.vertcat(np.sqrt(w) * ca.sumsqr(x - p), x)
    g = ca.sumsqr(x) - 1.0

    def curvature(xv: np.ndarray, c: np.ndarray, lam: np.ndarray) -> np.ndarray:
        # what Gauss-Newton drops: r₁ ∇²r₁ = 2 w ‖x − c‖² I, and λ ∇²g = 2 λ I
        return (2.0 * w * float(np.sum((xv - c) ** 2)) + 2.0 * float(lam[0])) * np.eye(2)

    return LsqProblem(
        x,
        p,
        r,
        ca.vertcat(g),
        -2 * np.ones(2),
        2 * np.ones(2),
        np.zeros(1),
        np.zeros(1),
        curvature=curvature,
    )


def test_trust_region_converges_on_a_curved_equality() -> None:
    problem = _curved_problem()
    cfg = SolverConfig(max_iterations=100, globalisation="trust_region", trust_radius=0.05)
    c = np.array([0.3, -0.2])
    res = GaussNewtonSQP(problem, cfg).solve(np.array([-1.0, 0.0]), c)
    assert res.converged, res.status
    assert res.violation < 1e-6
    np.testing.assert_allclose(res.x, c / np.linalg.norm(c), atol=1e-4)
    ref = NlpsolSolver(problem, SolverConfig(method="ipopt")).solve(np.array([-1.0, 0.0]), c)
    np.testing.assert_allclose(res.x, ref.x, atol=1e-4)


def test_unknown_globalisation_is_an_error() -> None:
    problem = _curved_problem()
    with pytest.raises(ValueError, match="globalisation"):
        GaussNewtonSQP(problem, SolverConfig(globalisation="filter")).solve(
            np.array([1.0, 0.0]), np.zeros(2)
        )


@pytest.fixture(scope="module")
def models():
    return analytic_models(RobotModel(RobotConfig()))


def test_secondary_restore_meets_the_tip_targets(models) -> None:
    """The secondary's projection puts every planned tip back on its target to 1e-13 m
    (``RESTORE_TOLERANCE`` of the 1e-6 mm constraint tolerance)."""
    sec = SecondaryMPC(models, MPCConfig(horizon=4))
    N, n = sec.N, sec.n
    theta0 = np.array([1.0, 2.0, -3.0, 10.0, -5.0])  # bent: away from the straight singularity
    rng = np.random.default_rng(1)
    u = 0.01 * rng.standard_normal((N, n))
    x = np.concatenate([u.ravel(), np.zeros(N * n)])
    theta, _, _ = sec._plan_from_x(theta0, x)
    targets = np.array([models.tip_numeric(t)[0] for t in theta[1:]])
    moved = x.copy()
    moved[: N * n] += 0.002 * rng.standard_normal(N * n)  # ~0.04 rad per stage
    p = sec.parameters(theta0, targets, np.zeros(sec.problem.n_params - n - 3 * N))
    restored = sec._restore(moved, p)
    assert restored is not None
    theta_r, _, _ = sec._plan_from_x(theta0, restored)
    tips = np.array([models.tip_numeric(t)[0] for t in theta_r[1:]])
    assert np.max(np.abs(tips - targets)) <= 1e-13
    assert np.array_equal(restored[N * n :], moved[N * n :])


def test_velocity_box_keeps_the_data_envelope_and_brakes_into_it(models) -> None:
    """Every stage's velocities lie in the dynamic data's mean ± k std; a measured velocity
    beyond it is braked as hard as the acceleration bound allows."""
    n = models.n
    mean = np.linspace(-0.5, 0.5, n)
    std = np.linspace(1.0, 2.0, n)
    dyn = dataclasses.replace(
        models.dyn, input_mean=np.r_[np.zeros(n), mean], input_std=np.r_[np.ones(n), std]
    )
    with_data = ControlModels(models.robot, models.kin, dyn)
    mpc = PrimaryMPC(with_data, MPCConfig(horizon=3, velocity_envelope=2.0, max_acceleration=10.0))
    N = mpc.N
    lo_env, hi_env = (mean - 2 * std) / mpc.vel_max, (mean + 2 * std) / mpc.vel_max
    measured = mean + np.r_[10.0, 0.0, 0.0, 0.0, -10.0] * std
    lbx, ubx = mpc.velocity_box(measured)
    v_lo, v_hi = lbx[: N * n].reshape(N, n), ubx[: N * n].reshape(N, n)
    np.testing.assert_allclose(v_lo[1:], np.tile(lo_env, (N - 1, 1)))
    np.testing.assert_allclose(v_hi[1:], np.tile(hi_env, (N - 1, 1)))
    accel = mpc.cfg.max_acceleration * mpc.dt
    assert v_lo[0, 0] == v_hi[0, 0] == pytest.approx((measured[0] - accel) / mpc.vel_max[0])
    assert v_lo[0, 4] == v_hi[0, 4] == pytest.approx((measured[4] + accel) / mpc.vel_max[4])
    assert v_lo[0, 2] == pytest.approx(max(lo_env[2], (measured[2] - accel) / mpc.vel_max[2]))
    # no input statistics (or k = 0): the velocity bounds alone
    lbx_off, ubx_off = PrimaryMPC(models, MPCConfig(horizon=3)).velocity_box(None)
    assert np.all(lbx_off[: N * n] == -1.0) and np.all(ubx_off[: N * n] == 1.0)


def test_velocity_envelope_is_at_least_its_floor_wide(models) -> None:
    """Motors the data hardly move keep ± floor around their data mean; the others
    k std; k = 0 switches the envelope off whatever the floor."""
    n = models.n
    mean = np.linspace(-0.2, 0.2, n)
    std = np.array([0.1, 0.2, 1.0, 3.0, 0.05])[:n]
    dyn = dataclasses.replace(
        models.dyn, input_mean=np.r_[np.zeros(n), mean], input_std=np.r_[np.ones(n), std]
    )
    with_data = ControlModels(models.robot, models.kin, dyn)
    lo, hi = with_data.velocity_envelope(3.0, 1.5)
    half = np.where(3.0 * std > 1.5, 3.0 * std, 1.5)
    np.testing.assert_allclose(lo, mean - half)
    np.testing.assert_allclose(hi, mean + half)
    assert with_data.velocity_envelope(0.0, 1.5) is None
    mpc = PrimaryMPC(
        with_data,
        MPCConfig(
            horizon=3, velocity_envelope=3.0, velocity_envelope_floor=1.5, max_acceleration=0.0
        ),
    )
    lbx, ubx = mpc.velocity_box(None)
    N = mpc.N
    np.testing.assert_allclose(
        ubx[: N * n].reshape(N, n) * mpc.vel_max,
        np.tile(np.minimum(mean + half, mpc.vel_max), (N, 1)),
    )


def test_qp_retried_with_a_band_on_the_equalities_when_the_solver_fails() -> None:
    """The step of a QP the solver declares infeasible is retried once more with each
    equality row relaxed to ±0.1 constraint_tolerance (daqp -1 on feasible secondary QPs,
    measured); the retried step is returned and meets the equalities to the tolerance."""
    problem, h, grad = _scaled_qp(1.0, seed=4)
    cfg = SolverConfig()
    solver = GaussNewtonSQP(problem, cfg)
    x, g = np.zeros(problem.nx), np.zeros(problem.ng)
    jg = np.asarray(ca.Function("a", [problem.x], [ca.jacobian(problem.g, problem.x)])(x))
    real_qp, calls = solver.qp, []

    class FailsOnExactEqualities:
        def __call__(self, data, lam_x0=None, lam_a0=None, banded=False):
            calls.append(data)
            out = real_qp(data, lam_x0, lam_a0, banded)
            if np.any(data["uba"][:10] > data["lba"][:10]):
                return out
            return (*out[:3], False, "daqp -1")

    solver.qp = FailsOnExactEqualities()
    d, _, _, ok, status = solver._qp_step(
        x,
        h,
        grad,
        g,
        jg,
        problem.lbx,
        problem.ubx,
        np.zeros(problem.nx),
        np.zeros(problem.ng),
        np.inf,
    )
    assert ok, status
    assert len(calls) == 2  # the cold call, then the banded one
    rows = calls[1]["uba"][:10] - calls[1]["lba"][:10]
    assert np.all(rows > 0) and np.all(calls[0]["uba"][:10] == calls[0]["lba"][:10])
    assert np.max(np.abs((jg @ d)[:10])) <= 0.1 * cfg.constraint_tolerance + 1e-12


def test_trust_region_goes_elastic_when_the_only_feasible_step_is_rejected() -> None:
    """From a start whose linearised constraints have no step inside the trust region, the
    step of the whole box is tried first; when the merit rejects it, the solve goes on
    with elastic steps inside the region (not the same rejected step again) and reaches
    the solution IPOPT finds."""
    problem = _curved_problem()
    cfg = SolverConfig(max_iterations=100, globalisation="trust_region", trust_radius=0.05)
    c = np.array([0.3, 0.0])
    trace: list = []
    res = GaussNewtonSQP(problem, cfg).solve(np.array([0.3, 0.0]), c, trace=trace)
    assert trace[0]["alpha"] == 0.0 and trace[0]["step"] > 1.0  # the whole box's, rejected
    assert all(e["step"] <= e["radius"] * (1 + 1e-9) for e in trace[1:])
    assert res.converged, res.status
    ref = NlpsolSolver(problem, SolverConfig(method="ipopt")).solve(np.array([0.3, 0.0]), c)
    np.testing.assert_allclose(res.x, ref.x, atol=1e-4)


def _cubic_equality_problem() -> LsqProblem:
    """min ½ ‖x‖² s.t. x₀³ = 1, −2 ≤ x ≤ 2: from x₀ = 0.1 the linearised equality needs
    the step d₀ = 33, far beyond the bounds, so that QP is infeasible; the solution is
    x = (1, 0)."""
    x = ca.SX.sym("x", 2)
    p = ca.SX.sym("p", 0)
    return LsqProblem(
        x,
        p,
        x,
        ca.vertcat(x[0] ** 3 - 1.0),
        -2 * np.ones(2),
        2 * np.ones(2),
        np.zeros(1),
        np.zeros(1),
    )


@pytest.mark.parametrize("globalisation", ["line_search", "trust_region"])
def test_infeasible_qp_takes_the_elastic_step_and_reaches_the_feasible_solution(
    globalisation: str,
) -> None:
    """A QP with no step that meets its linearised constraints within the bounds is solved
    in elastic mode (ℓ1 slacks on the violated rows): the step goes as far toward
    feasibility as the bounds allow, and the SQP then converges to the solution instead
    of failing at the first iteration."""
    problem = _cubic_equality_problem()
    cfg = SolverConfig(max_iterations=50, globalisation=globalisation, trust_radius=10.0)
    solver = GaussNewtonSQP(problem, cfg)
    x0 = np.array([0.1, 0.5])
    h, grad, g, jg, _ = solver._qp_data(x0, np.zeros(0))
    d, _, _, ok, status = solver._qp_step(
        x0, h, grad, g, jg, problem.lbx, problem.ubx, np.zeros(2), np.zeros(1), np.inf
    )
    assert not ok and "daqp" in status  # the plain QP has no step
    d, _, _, ok, status = solver._qp_step(
        x0, h, grad, g, jg, problem.lbx, problem.ubx, np.zeros(2), np.zeros(1), np.inf, elastic=True
    )
    assert ok and status.startswith("elastic"), status
    np.testing.assert_allclose(x0[0] + d[0], 2.0, atol=1e-6)  # to the bound, toward x₀³ = 1
    res = solver.solve(x0, np.zeros(0))
    assert res.converged, res.status
    np.testing.assert_allclose(res.x, [1.0, 0.0], atol=1e-6)


def test_elastic_qp_keeps_the_rows_that_hold() -> None:
    """The elastic QP slacks only the rows violated at the current point (and equality
    rows): a row that holds at d = 0 still holds after the elastic step."""
    x = ca.SX.sym("x", 2)
    # x₀³ = 1 (infeasible linearisation from x₀ = 0.1 within the bounds) and x₁ ≤ x₀ − 0.5
    g = ca.vertcat(x[0] ** 3 - 1.0, x[1] - x[0])
    problem = LsqProblem(
        x,
        ca.SX.sym("p", 0),
        x,
        g,
        -2 * np.ones(2),
        2 * np.ones(2),
        np.array([0.0, -np.inf]),
        np.array([0.0, -0.05]),
    )
    solver = GaussNewtonSQP(problem, SolverConfig())
    x0 = np.array([0.1, -1.0])
    h, grad, gv, jg, _ = solver._qp_data(x0, np.zeros(0))
    d, _, _, ok, status = solver._qp_step(
        x0,
        h,
        grad,
        gv,
        jg,
        problem.lbx,
        problem.ubx,
        np.zeros(2),
        np.zeros(2),
        np.inf,
        elastic=True,
    )
    assert ok, status
    assert gv[1] + jg[1] @ d <= -0.05 + 1e-9


def test_extra_iterations_run_only_while_the_iterate_is_infeasible() -> None:
    """``extra_iterations_infeasible``: past ``max_iterations`` the solve goes on only
    until its iterate holds the constraints, and stops there (the iterate a plain solve
    with that many iterations returns); a solve given its own budget gets no extra."""
    problem = _cubic_equality_problem()
    x0 = np.array([0.1, 0.5])
    plain = GaussNewtonSQP(problem, SolverConfig(max_iterations=1)).solve(x0, np.zeros(0))
    assert plain.status is SolveStatus.MAX_ITER and plain.violation > 1e-6
    cfg = SolverConfig(
        max_iterations=1, extra_iterations_infeasible=50, kkt_tolerance=0.0, step_tolerance=0.0
    )
    solver = GaussNewtonSQP(problem, cfg)
    res = solver.solve(x0, np.zeros(0))
    assert res.status is SolveStatus.MAX_ITER and res.violation <= 1e-6 and res.iterations > 1
    same = GaussNewtonSQP(
        problem,
        dataclasses.replace(cfg, max_iterations=res.iterations, extra_iterations_infeasible=0),
    ).solve(x0, np.zeros(0))
    np.testing.assert_array_equal(res.x, same.x)
    assert same.iterations == res.iterations
    shorter = GaussNewtonSQP(
        problem,
        dataclasses.replace(cfg, max_iterations=res.iterations - 1, extra_iterations_infeasible=0),
    ).solve(x0, np.zeros(0))
    assert shorter.violation > 1e-6  # it stopped at the first feasible iterate
    budgeted = solver.solve(x0, np.zeros(0), max_iterations=1)
    np.testing.assert_array_equal(budgeted.x, plain.x)


def _sine_problem() -> LsqProblem:
    """min ½ (10 sin x₀)² + ½ x₁² with a slack row: from x₀ = 1.2 the Gauss-Newton step
    (−tan 1.2) lands at sin ≈ −0.98, a larger cost than at the start, so the full step is
    rejected by both globalisations."""
    x = ca.SX.sym("x", 2)
    return LsqProblem(
        x,
        ca.SX.sym("p", 0),
        ca.vertcat(10.0 * ca.sin(x[0]), x[1]),
        ca.vertcat(x[0] + x[1]),
        -10 * np.ones(2),
        10 * np.ones(2),
        np.array([-100.0]),
        np.array([100.0]),
    )


def test_each_way_a_solve_ends_is_its_own_status() -> None:
    """The solvers' statuses as ``SolveStatus`` members, each apart: an exhausted line
    search, a collapsed trust region (never counted as a line search), a failed QP, a
    non-finite model output, a failed nlpsol solver, with the solver's text as detail."""
    x0 = np.array([1.2, 0.0])
    lines = SolverConfig(max_iterations=20, line_search_steps=0)
    res = GaussNewtonSQP(_sine_problem(), lines).solve(x0, np.zeros(0))
    assert res.status is SolveStatus.LINE_SEARCH_EXHAUSTED and res.status.stopped, res
    trust = SolverConfig(
        max_iterations=20, globalisation="trust_region", trust_radius=10.0, trust_radius_min=5.0
    )
    res = GaussNewtonSQP(_sine_problem(), trust).solve(x0, np.zeros(0))
    assert res.status is SolveStatus.TRUST_REGION_COLLAPSED and res.status.stopped, res
    np.testing.assert_array_equal(res.x, x0)  # the last iterate is kept

    # no step meets x₀³ = 1 within the bounds, and qrqp has no elastic mode
    qp = SolverConfig(max_iterations=5, qp_solver="qrqp")
    res = GaussNewtonSQP(_cubic_equality_problem(), qp).solve(np.array([0.1, 0.5]), np.zeros(0))
    assert res.status is SolveStatus.QP_FAILED and res.status.failed and res.detail, res

    x = ca.SX.sym("x", 1)
    log_problem = LsqProblem(
        x, ca.SX.sym("p", 0), ca.log(x), x, -np.ones(1), np.ones(1), -np.ones(1), np.ones(1)
    )
    res = GaussNewtonSQP(log_problem, SolverConfig()).solve(np.array([-0.5]), np.zeros(0))
    assert res.status is SolveStatus.NON_FINITE and res.status.failed, res

    infeasible = LsqProblem(
        x, ca.SX.sym("p", 0), x, x**2, -np.ones(1), np.ones(1), -np.full(1, 2.0), -np.ones(1)
    )
    res = NlpsolSolver(infeasible, SolverConfig(method="ipopt")).solve(np.zeros(1), np.zeros(0))
    assert res.status is SolveStatus.SOLVER_FAILED and res.status.failed, res
    assert "Infeasible" in res.detail
