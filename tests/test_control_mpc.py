"""Primary / secondary MPC, the Hi-MPC fallback chain and the pseudo-inverse baseline, on
closed-form stand-in models (fast) and one tiny trained BNN."""

from __future__ import annotations

from dataclasses import replace

import casadi as ca
import numpy as np
import pytest

from himpc_cli.control import (
    Bounds,
    ControlState,
    HiMPC,
    HiMPCConfig,
    MPCConfig,
    PathConfig,
    PathProgress,
    PinvConfig,
    PinvController,
    PrimaryMPC,
    SecondaryMPC,
    SolverConfig,
    filter_command,
    make_path,
)
from himpc_cli.control.models import analytic_models
from himpc_cli.control.primary import RHO_UNIT
from himpc_cli.control.sqp import SQPResult
from himpc_cli.control.status import SolveStatus
from himpc_cli.robot.config import RobotConfig
from himpc_cli.robot.model import RobotModel

THETA_NOM = np.array([43.27, -3.09, -12.69, 35.36, -6.46])
"""A posture on the 15 mm circle (approximate-model IK of its first point) [rad]."""
N = 6


@pytest.fixture(scope="module")
def robot() -> RobotModel:
    # a 50 mm tool (the default's first segment is 9 mm): the geometry THETA_NOM is for
    return RobotModel(RobotConfig(link_lengths=[0.003, 0.008, 0.010, 0.008, 0.010, 0.006, 0.005]))


@pytest.fixture(scope="module")
def models(robot: RobotModel):
    return analytic_models(
        robot,
        tip_var_center=THETA_NOM,
        tip_var_gain=50.0,
        tip_var_scale=np.array([50.0, 5.0, 5.0, 10.0, 10.0]),
    )


def cfg(**kw) -> MPCConfig:
    """MPC settings of these tests: the paper's cost (no ℓ1 slack term) with the weights
    read in SI (their numbers were chosen so)."""
    from himpc_cli.control import MPCWeights

    solver = kw.pop("solver", SolverConfig(max_iterations=10))
    weights = kw.pop("weights", MPCWeights(length_unit="m", slack_linear=[0.0]))
    margin = kw.pop("torque_model_margin", 0.0)
    return MPCConfig(horizon=N, solver=solver, weights=weights, torque_model_margin=margin, **kw)


def static_target(robot: RobotModel, delta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    p = robot.approx.tip_positions((THETA_NOM + delta)[None])[0]
    return np.tile(p, (N, 1)), np.zeros((N, 3))


def test_problem_is_pure_sx_and_parametric(models) -> None:
    mpc = PrimaryMPC(models, cfg())
    pr = mpc.problem
    for expr in (pr.x, pr.p, pr.r, pr.g, pr.jr, pr.jg):
        assert isinstance(expr, ca.SX)
    f = ca.Function("f", [pr.x, pr.p], [pr.r, pr.g])
    assert f.is_a("SXFunction")
    n = models.n
    assert pr.n_params == n + 6 * N + N * (4 * n + 4 * n * n)  # θ0, P_d, ΔP_d, per-stage lin
    # the residual depends on the state and the reference parameters
    jac = ca.jacobian(pr.r, pr.p)
    dep = np.asarray(ca.DM(jac.sparsity(), 1)).any(axis=0)
    assert dep[:n].all() and dep[n : n + 6 * N].all()
    # the stage-wise chain-rule Jacobians equal CasADi's
    rng = np.random.default_rng(0)
    x = rng.uniform(-0.05, 0.05, pr.nx)
    p = mpc.parameters(THETA_NOM, *static_target(models.robot, np.ones(5)), np.ones(n))
    assert p.size == pr.n_params
    f1 = ca.Function("a", [pr.x, pr.p], [pr.jr, pr.jg])
    f2 = ca.Function("b", [pr.x, pr.p], [ca.jacobian(pr.r, pr.x), ca.jacobian(pr.g, pr.x)])
    for a, b in zip(f1(x, p), f2(x, p), strict=True):
        assert float(ca.mmax(ca.fabs(a - b))) < 1e-9 * (1 + float(ca.mmax(ca.fabs(b))))


@pytest.mark.parametrize("dynamic_model", ["linearised", "full"])
def test_primary_tracks_reachable_reference(robot, models, dynamic_model: str) -> None:
    mpc = PrimaryMPC(models, cfg(dynamic_model=dynamic_model))
    pd, dpd = static_target(robot, np.array([3.0, 0.5, -0.5, 1.0, 1.0]))
    theta, theta_dot = THETA_NOM.copy(), np.zeros(5)
    for _ in range(15):
        sol = mpc.solve(theta, pd, dpd, theta_dot)
        assert sol.success, sol.status
        assert np.all(np.abs(sol.theta_dot) <= models.bounds.velocity + 1e-9)
        assert np.all(np.abs(sol.theta) <= models.bounds.position + 1e-9)
        assert np.all((0 <= sol.s) & (sol.s <= 1)) and np.all(sol.rho >= -1e-12)
        theta, theta_dot = sol.theta[1], sol.theta_dot[0]
    err = robot.approx.tip_positions(theta[None])[0] - pd[0]
    assert np.linalg.norm(err) < 2e-5  # 20 µm (W_P balances W_v, W_t: not exactly zero)


@pytest.mark.parametrize("margin", [0.0, 0.25])
def test_torque_tightening_is_active(robot, margin: float) -> None:
    # Γ̃ = c θ̇ and σ_τ = σ: the 3σ-tightened bound with the model margin m allows
    # |θ̇| ≤ (τ_M − 3σ)/((1 + m) c) only.
    c, sigma, tau_max = 0.5, 0.1, 1.0
    bounds = Bounds(robot.position_bounds, robot.velocity_bounds, np.full(5, tau_max))
    models = analytic_models(robot, torque_damping=c, torque_std=sigma, bounds=bounds)
    mpc = PrimaryMPC(models, cfg(dynamic_model="full", torque_model_margin=margin))
    pd, dpd = static_target(robot, np.array([60.0, 0.0, 0.0, 0.0, 0.0]))  # far: wants speed
    sol = mpc.solve(THETA_NOM, pd, dpd, np.zeros(5))
    assert sol.success
    limit = (tau_max - 3 * sigma) / ((1 + margin) * c)
    u = np.abs(sol.theta_dot[0])
    assert u.max() <= limit * (1 + 1e-4)
    assert u.max() >= 0.99 * limit  # the tightened bound is the active one
    assert np.max((1 + margin) * np.abs(sol.torque[0]) + 3 * sigma) <= tau_max + 1e-4
    assert np.max(sol.rho) < 1e-5


@pytest.mark.parametrize("slack_linear", [0.0, 1e9])
def test_exact_slack_penalty_keeps_bounds_at_mm_weights(robot, slack_linear: float) -> None:
    # At the paper's weights read in mm, tracking error is so expensive that the quadratic
    # slack cost alone lets the soft torque bound give way; the ℓ1 term keeps it hard.
    from himpc_cli.control import MPCWeights

    c, sigma, tau_max = 0.5, 0.1, 1.0
    bounds = Bounds(robot.position_bounds, robot.velocity_bounds, np.full(5, tau_max))
    models = analytic_models(robot, torque_damping=c, torque_std=sigma, bounds=bounds)
    weights = MPCWeights(slack_linear=[slack_linear])  # length_unit mm (the default)
    mpc = PrimaryMPC(
        models,
        cfg(
            dynamic_model="full",
            weights=weights,
            solver=SolverConfig(max_iterations=30, apply_unconverged=True),
        ),
    )
    pd, dpd = static_target(robot, np.array([60.0, 0.0, 0.0, 0.0, 0.0]))
    sol = mpc.solve(THETA_NOM, pd, dpd, np.zeros(5))
    assert sol.success, sol.status
    excess = np.max(np.abs(sol.torque) + 3 * sigma) - tau_max
    if slack_linear == 0.0:
        assert np.max(sol.rho) > 1e-3 and excess > 1e-3  # the soft bound gives way
    else:
        assert np.max(sol.rho) < 1e-9 and excess < 1e-6


def test_secondary_keeps_task_and_reduces_variance(robot, models) -> None:
    # σ_P² ~ 1e-7 m² here: the paper's W_σP = 1e10 makes its cost ~1e-4, negligible next
    # to W_v; a larger weight makes the self-motion that lowers σ_P² visible.
    from himpc_cli.control import MPCWeights

    prim = PrimaryMPC(models, cfg())
    sec = SecondaryMPC(
        models,
        cfg(
            solver=SolverConfig(max_iterations=30),
            weights=MPCWeights(length_unit="m", variance=1e13, slack_linear=[0.0]),
        ),
    )
    theta0 = THETA_NOM + np.array([0.0, 1.5, -1.0, 2.0, -2.0])  # away from low variance
    pd, dpd = static_target(robot, np.array([2.0, 1.5, -1.0, 2.0, -2.0]))
    p_sol = prim.solve(theta0, pd, dpd, np.zeros(5))
    s_sol = sec.solve(theta0, p_sol, np.zeros(5), prim.last_lin)
    assert s_sol.success, s_sol.status
    np.testing.assert_allclose(s_sol.tip, p_sol.tip, atol=1e-8)  # 10 nm
    assert s_sol.tip_var.sum() < 0.97 * p_sol.tip_var.sum()
    assert np.all(np.abs(s_sol.theta_dot) <= models.bounds.velocity + 1e-9)


def test_nlpsol_solver_reaches_same_optimum(robot, models) -> None:
    pd, dpd = static_target(robot, np.array([3.0, 0.5, -0.5, 1.0, 1.0]))
    gn = PrimaryMPC(models, cfg(solver=SolverConfig(max_iterations=30, step_tolerance=1e-9)))
    ip = PrimaryMPC(models, cfg(solver=SolverConfig(method="ipopt")))
    a = gn.solve(THETA_NOM, pd, dpd, np.zeros(5))
    b = ip.solve(THETA_NOM, pd, dpd, np.zeros(5))
    assert a.success and b.success
    assert a.cost == pytest.approx(b.cost, rel=1e-5)
    np.testing.assert_allclose(a.theta_dot, b.theta_dot, atol=1e-3)


def failed(mpc) -> SQPResult:
    n = mpc.problem.nx
    return SQPResult(
        np.zeros(n),
        np.zeros(n),
        np.zeros(mpc.problem.ng),
        SolveStatus.QP_FAILED,
        1,
        np.nan,
        np.inf,
        0.0,
        detail="forced",
    )


def test_fallback_chain(robot, models, monkeypatch) -> None:
    ctl = HiMPC(models, HiMPCConfig(primary=cfg(), secondary=cfg()))
    path = make_path(PathConfig(center=[0.0, 0.0], size=0.015, z=0.045, duration=20.0))
    prog = PathProgress(path)
    state = ControlState(THETA_NOM.copy(), np.zeros(5), THETA_NOM.copy())
    b = models.bounds

    def apply(decision) -> None:
        assert np.all(np.abs(decision.theta_cmd) <= b.position)
        assert np.all(np.abs(decision.theta_cmd - state.theta_cmd) <= b.velocity * 0.2)
        state.theta = decision.theta_cmd.copy()
        state.theta_cmd = decision.theta_cmd.copy()
        prog.advance(decision.s, 0.2)

    d = ctl.step(state, prog)
    assert d.source == "secondary" and d.primary_status and d.secondary_status
    apply(d)
    monkeypatch.setattr(ctl.secondary.solver, "solve", lambda *a, **k: failed(ctl.secondary))
    d = ctl.step(state, prog)
    assert d.source == "primary" and d.secondary_status is SolveStatus.QP_FAILED
    assert d.secondary_detail == "forced"
    apply(d)
    monkeypatch.setattr(ctl.primary.solver, "solve", lambda *a, **k: failed(ctl.primary))
    sources = []
    for _ in range(N + 1):
        d = ctl.step(state, prog)
        sources.append(d.source)
        prev = state.theta_cmd.copy()
        apply(d)
    assert sources[: N - 1] == ["shifted_plan"] * (N - 1)
    assert sources[N - 1 :] == ["hold", "hold"]
    np.testing.assert_array_equal(state.theta_cmd, prev)  # hold = previous command
    assert d.s == 0.0


def test_command_filter_projects_onto_bounds() -> None:
    pos, vel = np.array([1.0, 1.0]), np.array([2.0, 2.0])
    cmd, clamped = filter_command(
        np.array([0.9, 0.0]), np.array([5.0, -50.0]), 0.1, np.array([0.9, 0.0]), pos, vel, 0.0
    )
    np.testing.assert_allclose(cmd, [1.0, -0.2])
    assert clamped
    cmd, clamped = filter_command(
        np.zeros(2), np.array([1.0, -1.0]), 0.1, np.zeros(2), pos, vel, 0.0
    )
    np.testing.assert_allclose(cmd, [0.1, -0.1])
    assert not clamped


def test_pinv_converges_to_static_target(robot, models) -> None:
    ctl = PinvController(models, PinvConfig(gain=2.5, dt=0.2))
    target = robot.approx.tip_positions((THETA_NOM + np.array([5, 1, -1, 2, 2.0]))[None])[0]
    theta = THETA_NOM.copy()
    for _ in range(40):
        theta = theta + 0.2 * ctl.velocity(theta, target, np.zeros(3))
    assert np.linalg.norm(robot.approx.tip_positions(theta[None])[0] - target) < 1e-8
    prog = PathProgress(make_path("circle"))
    d = ctl.step(ControlState(THETA_NOM, np.zeros(5)), prog)
    assert d.source == "pinv" and d.s == 1.0 and d.theta_cmd.shape == (5,)


@pytest.fixture(scope="module")
def trained_groups(robot):
    """Tiny kinematic and dynamic BNN groups trained for a few epochs near THETA_NOM."""
    from himpc_cli.bnn import BNNSpec, TrainConfig, fit_laplace, train_bnn_group

    rng = np.random.default_rng(0)
    theta = THETA_NOM + rng.normal(size=(200, 5)) * np.array([20, 1, 1, 2, 2])
    theta_dot = rng.normal(size=(200, 5))
    p_err = robot.true.tip_positions(theta) - robot.approx.tip_positions(theta)
    tau = 0.2 * theta_dot + 0.01 * rng.normal(size=(200, 5))
    tc = TrainConfig(max_epochs=5, batch_size=64, progress=False, min_train_samples=20)
    kin = train_bnn_group(theta, p_err, BNNSpec(5, (8,), 3, noise_var=1e-8), tc, seed=0)
    dyn = train_bnn_group(
        np.hstack([theta, theta_dot]), tau, BNNSpec(10, (8, 4), 5, noise_var=1e-4), tc, seed=0
    )
    return fit_laplace(kin, theta, p_err), fit_laplace(dyn, np.hstack([theta, theta_dot]), tau)


@pytest.mark.parametrize("posterior", ["meanfield", "laplace"])
def test_secondary_numeric_variance_rows_equal_the_sx_rows(
    robot, trained_groups, posterior: str
) -> None:
    """With a trained BNN the Gauss-Newton solver takes the secondary's σ_P² rows from the
    batched numeric form: they, their Jacobian, and the QP data built from them equal the
    SX problem's (the one IPOPT solves), at a point off the primary's plan."""
    from himpc_cli.control import ControlModels

    kin, dyn = trained_groups
    models = ControlModels(robot, kin, dyn, posterior=posterior)
    mpc = SecondaryMPC(models, cfg())
    pr = mpc.problem
    assert pr.numeric is not None and pr.numeric.rows.size == 3 * N
    rng = np.random.default_rng(1)
    x = np.concatenate([0.05 * rng.standard_normal(N * 5), np.full(N * 5, 0.01)])
    lin = mpc.linearisation_params(THETA_NOM, np.zeros(5))
    p = mpc.parameters(
        THETA_NOM, np.tile(robot.approx.tip_positions(THETA_NOM[None])[0], (N, 1)), lin
    )
    full = ca.Function("full", [pr.x, pr.p], [pr.r, pr.jr])
    r_sx, jr_sx = (np.asarray(a) for a in full(x, p))
    rows, jac = pr.numeric.evaluate(x, p, True)
    np.testing.assert_allclose(
        rows, r_sx.ravel()[pr.numeric.rows], rtol=1e-9, atol=1e-12 * np.abs(rows).max()
    )
    ref_jac = jr_sx[pr.numeric.rows]
    np.testing.assert_allclose(jac, ref_jac, rtol=1e-7, atol=1e-9 * np.abs(ref_jac).max())
    h, grad, _, _, f = mpc.solver._qp_data(x, p)
    np.testing.assert_allclose(h, jr_sx.T @ jr_sx, rtol=1e-7, atol=1e-9 * np.abs(h).max())
    ref_grad = jr_sx.T @ r_sx.ravel() + mpc.solver.linear
    np.testing.assert_allclose(grad, ref_grad, rtol=1e-7, atol=1e-9 * np.abs(ref_grad).max())
    ref_f = 0.5 * float(r_sx.ravel() @ r_sx.ravel()) + float(mpc.solver.linear @ x)
    assert f == pytest.approx(ref_f, rel=1e-9)
    assert mpc.solver._values(x, p)[0] == pytest.approx(ref_f, rel=1e-9)


def test_himpc_with_trained_bnn(robot, trained_groups) -> None:
    """Integration: tiny BNN groups trained for a few epochs drive Hi-MPC steps."""
    from himpc_cli.control import ControlModels

    models = ControlModels(robot, *trained_groups)
    ctl = HiMPC(models, HiMPCConfig(primary=cfg(), secondary=cfg()))
    prog = PathProgress(make_path("circle"))
    state = ControlState(THETA_NOM.copy(), np.zeros(5), THETA_NOM.copy())
    for _ in range(3):
        d = ctl.step(state, prog)
        assert d.source in ("secondary", "primary")
        assert np.all(np.isfinite(d.theta_cmd)) and np.isfinite(d.torque_std).all()
        state = ControlState(d.theta_cmd, d.theta_dot_cmd, d.theta_cmd)
        prog.advance(d.s, 0.2)


def test_linearise_along_reuses_a_recent_linearisation(robot, trained_groups) -> None:
    """The primary and the secondary linearise along the same shifted plan: the second
    call returns the first one's values (equal to a fresh map evaluation), as copies."""
    from himpc_cli.control import ControlModels

    models = ControlModels(robot, *trained_groups, posterior="meanfield")
    rng = np.random.default_rng(2)
    x = np.vstack([THETA_NOM[:, None] + rng.normal(size=(5, N)), rng.normal(size=(5, N))])
    first = models.linearise_along(x)
    first[0][:] = np.nan  # a caller's edit must not reach the kept result
    again = models.linearise_along(x.copy())
    fresh = [np.asarray(a) for a in models.linearisation_map(N)(x)]
    for a, b in zip(again, fresh, strict=True):
        np.testing.assert_array_equal(a, b)
    other = models.linearise_along(x + 0.1)
    assert not np.array_equal(other[0], again[0])


@pytest.mark.parametrize("posterior", ["meanfield", "laplace"])
def test_numeric_horizon_maps_equal_the_sx_functions(robot, trained_groups, posterior) -> None:
    """The numpy linearisation and plan evaluation along a horizon equal the SX
    Functions they stand for (``torque_linearisation_along``, ``stage_eval``)."""
    from himpc_cli.control import ControlModels

    if posterior == "laplace" and trained_groups[0].laplace is None:
        pytest.skip("the cached groups carry no Laplace fit")
    models = ControlModels(robot, *trained_groups, posterior=posterior)
    rng = np.random.default_rng(5)
    theta = THETA_NOM + 0.5 * rng.normal(size=(N + 1, 5))
    theta_dot = rng.normal(size=(N, 5))
    x = np.vstack([theta[:-1].T, theta_dot.T])
    along = models.linearisation_map(N)(x)
    ref = [np.asarray(a) for a in models.torque_linearisation_along.map(N)(x)]
    for a, b in zip(along, ref, strict=True):
        np.testing.assert_allclose(a, b, rtol=1e-9, atol=1e-12)
    got = models.evaluate_plan(theta, theta_dot)
    want = [
        np.asarray(a).T for a in models.stage_eval.map(N)(theta[:-1].T, theta_dot.T, theta[1:].T)
    ]
    for a, b in zip(got, want, strict=True):
        np.testing.assert_allclose(a, b, rtol=1e-9, atol=1e-15)
    # the tip and its Jacobian, and the task equality's curvature λᵀ∇²P̃, against SX
    th_sym, lam_sym = ca.SX.sym("theta", 5), ca.SX.sym("lam", 3)
    tip = models.tip_sx(th_sym)
    ref_tip = ca.Function("ref_tip", [th_sym], [tip, ca.jacobian(tip, th_sym)]).map(N)
    lam = rng.normal(size=(3, N))
    ref_hess = ca.Function(
        "ref_hess", [th_sym, lam_sym], [ca.hessian(ca.dot(lam_sym, tip), th_sym)[0]]
    ).map(N)
    posts = theta[1:].T
    for a, b in zip(models.tip_jacobian_map(N)(posts), ref_tip(posts), strict=True):
        np.testing.assert_allclose(a, np.asarray(b), rtol=1e-9, atol=1e-15)
    curv = models.tip_curvature_map(N)(posts, lam)
    want_curv = np.asarray(ref_hess(posts, lam)).reshape(5, N, 5).transpose(1, 0, 2)
    assert np.max(np.abs(want_curv)) > 1e-6  # the BNN's and the DH model's curvature
    np.testing.assert_allclose(curv, want_curv, rtol=1e-9, atol=1e-15)
    one = models.tip_jacobian_map(1)(posts[:, 0])
    np.testing.assert_allclose(one[0], np.asarray(ref_tip(posts)[0])[:, 0], rtol=1e-12)


def test_secondary_keeps_the_primarys_slacks(robot) -> None:
    """Where the primary had to soften a torque bound (ρ > 0), the secondary plans its
    self-motions with exactly those slacks: it may not soften a bound further, nor trade
    slack for variance."""
    from himpc_cli.control import MPCWeights

    c, sigma, tau_max = 0.5, 0.1, 1.0
    bounds = Bounds(robot.position_bounds, robot.velocity_bounds, np.full(5, tau_max))
    models = analytic_models(
        robot,
        torque_damping=c,
        torque_std=sigma,
        bounds=bounds,
        tip_var_center=THETA_NOM,
        tip_var_gain=50.0,
    )
    weights = MPCWeights(slack_linear=[0.0])  # the soft bound gives way (see above)
    solver = SolverConfig(max_iterations=30, apply_unconverged=True)
    prim = PrimaryMPC(models, cfg(dynamic_model="full", weights=weights, solver=solver))
    sec = SecondaryMPC(
        models, cfg(dynamic_model="full", weights=weights, solver=SolverConfig(max_iterations=30))
    )
    pd, dpd = static_target(robot, np.array([60.0, 0.0, 0.0, 0.0, 0.0]))
    p_sol = prim.solve(THETA_NOM, pd, dpd, np.zeros(5))
    assert p_sol.success and np.max(p_sol.rho) > 1e-3
    boxes = []
    solve = sec.solver.solve

    def recording(*args, **kwargs):
        boxes.append((kwargs["lbx"].copy(), kwargs["ubx"].copy()))
        return solve(*args, **kwargs)

    sec.solver.solve = recording
    s_sol = sec.solve(THETA_NOM, p_sol, np.zeros(5), prim.last_lin)
    assert s_sol.status is SolveStatus.CONVERGED, s_sol.status
    unit = RHO_UNIT * tau_max
    held = p_sol.rho.ravel() / unit
    for lbx, ubx in boxes:  # every start's slack box is the primary's slack
        np.testing.assert_allclose(lbx[N * 5 :], held, atol=2e-9)
        np.testing.assert_allclose(ubx[N * 5 :], held, atol=2e-9)
    np.testing.assert_allclose(s_sol.rho, p_sol.rho, atol=2e-9 * unit)


def test_relinearised_pass_holds_the_slacks_its_start_needs(robot) -> None:
    """A re-linearised pass starts from the previous pass's plan, where the new
    linearisation equals the full BNN: the held slacks are raised to
    (1+m)|Γ̃| + cσ_τ − τ_M there (so that start is feasible), never lowered, and the
    velocity box is left alone."""
    c, sigma, tau_max, margin = 0.5, 0.1, 1.0, 0.25
    bounds = Bounds(robot.position_bounds, robot.velocity_bounds, np.full(5, tau_max))
    models = analytic_models(robot, torque_damping=c, torque_std=sigma, bounds=bounds)
    prim = PrimaryMPC(models, cfg(torque_model_margin=margin))
    sec = SecondaryMPC(models, cfg(torque_model_margin=margin))
    pd, dpd = static_target(robot, np.array([1.0, 0.0, 0.0, 0.0, 0.0]))
    p_sol = prim.solve(THETA_NOM, pd, dpd, np.zeros(5))
    torque = np.zeros((N, 5))
    torque[2, 1], torque[4, 3] = 0.9, -1.2  # beyond the tightened bound: needs slack
    std = np.full((N, 5), sigma)
    start = replace(p_sol, torque=torque, torque_std=std)
    lbx, ubx = sec.velocity_box(None)
    held = np.full(N * 5, 50.0)  # 0.05 N·m held by the primary everywhere
    lbx[N * 5 :] = ubx[N * 5 :] = held
    lbx0, ubx0 = lbx.copy(), ubx.copy()
    lo, hi = sec._slacks_for_start(start, lbx, ubx)
    needed = ((1 + margin) * np.abs(torque) + 3.0 * std - tau_max) / (RHO_UNIT * tau_max)
    expected = np.maximum(held, needed.ravel())
    np.testing.assert_allclose(lo[N * 5 :], expected, rtol=1e-12)
    np.testing.assert_allclose(hi[N * 5 :], expected, rtol=1e-12)
    assert expected[2 * 5 + 1] == pytest.approx((1.25 * 0.9 + 0.3 - 1.0) / RHO_UNIT)
    assert np.count_nonzero(expected > held) == 2
    np.testing.assert_array_equal(lo[: N * 5], lbx0[: N * 5])
    np.testing.assert_array_equal(hi[: N * 5], ubx0[: N * 5])
    np.testing.assert_array_equal(lbx, lbx0)  # the caller's box is not changed


def test_shifted_plan_that_breaks_a_torque_bound_is_no_start(robot) -> None:
    """A shifted secondary plan along which the full model breaks a tightened torque bound
    (with the held slacks) is not tried; a plan within the bounds is, with the
    linearisation along it."""
    c, sigma, tau_max = 0.5, 0.1, 1.0
    bounds = Bounds(robot.position_bounds, robot.velocity_bounds, np.full(5, tau_max))
    models = analytic_models(robot, torque_damping=c, torque_std=sigma, bounds=bounds)
    sec = SecondaryMPC(models, cfg())
    held = np.zeros(N * 5)
    slow = np.zeros(2 * N * 5)
    slow[: N * 5] = 1.0 / models.bounds.velocity[0]  # 1 rad/s: |Γ̃| + 3σ = 0.8 N·m
    lin = sec._feasible_torque_linearisation(THETA_NOM, slow, held)
    u = slow[: N * 5].reshape(N, 5) * sec.vel_max
    np.testing.assert_array_equal(lin, sec.linearisation_along(*sec._plan_points(THETA_NOM, u)))
    fast = slow.copy()
    fast[3 * 5 + 2] = 2.0 / models.bounds.velocity[2]  # stage 3, motor 2: 1.0 + 0.3 N·m
    assert sec._feasible_torque_linearisation(THETA_NOM, fast, held) is None
    # the primary's slack on that stage and motor (0.3 N·m) makes it a start again
    softened = held.copy()
    softened[3 * 5 + 2] = 0.3 / (RHO_UNIT * tau_max)
    assert sec._feasible_torque_linearisation(THETA_NOM, fast, softened) is not None


def test_tightening_cap_limits_the_sigma_margin_in_the_rows_and_the_slack(models) -> None:
    """``tightening_cap`` κ: the torque rows and the slack they need use min(cσ_τ, κ τ_M);
    below the cap they are the paper's cσ_τ rows, unchanged."""
    capped = PrimaryMPC(models, cfg(tightening_cap=0.5))
    plain = PrimaryMPC(models, cfg(tightening_cap=None))
    tau_max = capped.tau_max
    tau = np.array([[1.0, -2.0, 0.0, 0.5, 0.0]])
    std = np.array([[0.1, 0.2, 100.0, 5.0, 0.0]])
    expected = np.abs(tau) + np.minimum(3.0 * std, 0.5 * tau_max) - tau_max
    np.testing.assert_allclose(capped.slack_needed(tau, std), expected)
    np.testing.assert_allclose(plain.slack_needed(tau, std), np.abs(tau) + 3.0 * std - tau_max)
    t, s, r = (ca.SX.sym(k, 5) for k in ("tau", "std", "rho"))
    rows = ca.Function("rows", [t, s, r], capped._torque_rows(t, s, r))
    lower, upper = (np.asarray(v).ravel() for v in rows(tau[0], std[0], np.zeros(5)))
    margin = np.minimum(3.0 * std[0], 0.5 * tau_max)
    np.testing.assert_allclose(upper, (tau[0] + margin) / tau_max)
    np.testing.assert_allclose(lower, (tau[0] - margin) / tau_max)
