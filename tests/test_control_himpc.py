"""Hi-MPC step logic (fallback chain, scaling of shifted plans, logged reference, error
handling), the tip disturbance observer, the damped and clipped pseudo-inverse, and the
corrected start posture; on closed-form stand-in models (fast).

Solver failures are forced by monkeypatching the MPCs' ``solve`` with a wrapper that
raises or marks the real solution failed."""

from __future__ import annotations

import dataclasses

import casadi as ca
import numpy as np
import pytest

from himpc_cli.backends.base import CommandRejected, check_command
from himpc_cli.control import (
    ControlModels,
    ControlState,
    HiMPC,
    HiMPCConfig,
    MPCConfig,
    ObserverConfig,
    PathConfig,
    PathProgress,
    PinvConfig,
    PinvController,
    SolverConfig,
    TipDisturbanceObserver,
    make_observer,
    make_path,
)
from himpc_cli.control.models import analytic_bnn, analytic_models
from himpc_cli.control.status import SolveStatus
from himpc_cli.robot.config import RobotConfig
from himpc_cli.robot.model import RobotModel
from himpc_cli.tracking.config import TrackSettings
from himpc_cli.tracking.setup import check_workspace, start_posture

THETA_NOM = np.array([43.27, -3.09, -12.69, 35.36, -6.46])
"""A posture on the 15 mm circle (approximate-model IK of its first point) [rad]."""
N = 6
DT = 0.2


ALTERNATING_ERRORS = [0.002, -0.002, 0.003, -0.003, 0.004, -0.003, 0.0023]
"""The alternating link-length error set (the default ``robot=micro_iges``) [m]."""
LINK_LENGTHS_50MM = [0.003, 0.008, 0.010, 0.008, 0.010, 0.006, 0.005]
"""A 50 mm tool (the default's first segment is 9 mm) [m]: with ALTERNATING_ERRORS, the
geometry THETA_NOM and these tests' numbers were chosen for."""


@pytest.fixture(scope="module")
def robot() -> RobotModel:
    return RobotModel(
        RobotConfig(link_lengths=LINK_LENGTHS_50MM, link_length_errors=ALTERNATING_ERRORS)
    )


@pytest.fixture(scope="module")
def models(robot: RobotModel) -> ControlModels:
    return analytic_models(
        robot,
        tip_var_center=THETA_NOM,
        tip_var_gain=50.0,
        tip_var_scale=np.array([50.0, 5.0, 5.0, 10.0, 10.0]),
    )


def controller(models: ControlModels, observer: TipDisturbanceObserver | None = None) -> HiMPC:
    primary = MPCConfig(
        horizon=N, dt=DT, solver=SolverConfig(max_iterations=10, apply_unconverged=True)
    )
    secondary = MPCConfig(horizon=N, dt=DT, solver=SolverConfig(max_iterations=30))
    return HiMPC(models, HiMPCConfig(primary=primary, secondary=secondary), observer)


class Loop:
    """A kinematic closed loop: the robot reaches every command exactly."""

    def __init__(self, models: ControlModels, duration: float) -> None:
        self.models = models
        self.path = make_path(PathConfig(duration=duration))
        self.progress = PathProgress(self.path)
        self.state = ControlState(THETA_NOM.copy(), np.zeros(5), THETA_NOM.copy())

    def step(self, ctl: HiMPC | PinvController):
        tau = self.progress.tau
        d = ctl.step(self.state, self.progress)
        b = self.models.bounds
        check_command(
            d.theta_cmd,
            self.state.theta_cmd,
            DT,
            b.position,
            b.velocity,
            self.models.robot.motor_names,
        )
        self.state = ControlState(d.theta_cmd.copy(), d.theta_dot_cmd.copy(), d.theta_cmd.copy())
        self.progress.advance(d.s, DT)
        return d, tau


def record_primary(ctl: HiMPC, monkeypatch: pytest.MonkeyPatch) -> list:
    """Wrap the primary's solve to record (pd argument, solution) of every call."""
    calls: list = []
    solve = ctl.primary.solve

    def wrapped(theta0, pd, *args, **kwargs):
        sol = solve(theta0, pd, *args, **kwargs)
        calls.append((np.array(pd), sol))
        return sol

    monkeypatch.setattr(ctl.primary, "solve", wrapped)
    return calls


def fail(mpc, monkeypatch: pytest.MonkeyPatch, exc: BaseException | None = None) -> None:
    """From now on ``mpc.solve`` raises ``exc``, or (None) returns its real solution marked
    failed."""
    solve = mpc.solve

    def failing(*args, **kwargs):
        if exc is not None:
            raise exc
        return dataclasses.replace(solve(*args, **kwargs), status="failed: forced", success=False)

    monkeypatch.setattr(mpc, "solve", failing)


def expected_reference(path, tau: float, s: float) -> np.ndarray:
    """P_d(τ) + s (P_d(τ + Δt) − P_d(τ))."""
    return path.position(tau) + s * (path.position(tau + DT) - path.position(tau))


# ----------------------------------------------------------------------- fallback chain
def test_shifted_secondary_plan_uses_primary_scaling(models, monkeypatch) -> None:
    ctl = controller(models)
    loop = Loop(models, duration=4.0)  # fast: the velocity bounds force s < 1
    calls = record_primary(ctl, monkeypatch)
    for _ in range(5):
        d, _ = loop.step(ctl)
        assert d.source == "secondary"
    planned = calls[-1][1].s
    assert planned[1:].max() < 0.9  # the test needs a primary plan with s clearly below 1
    fail(ctl.secondary, monkeypatch)
    fail(ctl.primary, monkeypatch)
    for age in range(1, N):
        d, tau = loop.step(ctl)
        assert d.source == "shifted_plan"
        assert d.s == pytest.approx(planned[age], abs=1e-12)  # the secondary's s is 1
        np.testing.assert_allclose(d.reference, expected_reference(loop.path, tau, d.s), atol=1e-15)
    np.testing.assert_allclose(loop.progress.history[-(N - 1) :], planned[1:], atol=1e-12)
    d, _ = loop.step(ctl)
    assert d.source == "hold" and d.s == 0.0 and "no plan" in d.reason


def test_reference_is_the_current_step_whichever_plan(models, monkeypatch) -> None:
    ctl = controller(models)
    loop = Loop(models, duration=4.0)
    for _ in range(5):
        d, tau = loop.step(ctl)
        np.testing.assert_allclose(d.reference, expected_reference(loop.path, tau, d.s), atol=1e-15)
    fail(ctl.primary, monkeypatch)
    d, tau = loop.step(ctl)
    assert d.source == "shifted_plan" and 0.0 < d.s < 1.0
    np.testing.assert_allclose(d.reference, expected_reference(loop.path, tau, d.s), atol=1e-15)


def test_raising_solvers_fall_back_in_order(models, monkeypatch) -> None:
    ctl = controller(models)
    loop = Loop(models, duration=20.0)
    d, _ = loop.step(ctl)
    assert d.source == "secondary"
    fail(ctl.secondary, monkeypatch, RuntimeError("casadi says no"))
    d, _ = loop.step(ctl)
    assert d.source == "primary"
    assert d.secondary_status is SolveStatus.RAISED
    assert d.secondary_detail == "RuntimeError: casadi says no"
    fail(ctl.primary, monkeypatch, np.linalg.LinAlgError("singular KKT"))
    sources = []
    for _ in range(N + 1):
        prev = loop.state.theta_cmd.copy()
        d, _ = loop.step(ctl)
        sources.append(d.source)
        assert d.primary_status is SolveStatus.RAISED
        assert d.primary_detail == "LinAlgError: singular KKT"
        assert d.secondary_status is SolveStatus.SKIPPED
        assert d.secondary_detail == "primary failed"
    assert sources == ["shifted_plan"] * (N - 1) + ["hold", "hold"]
    np.testing.assert_array_equal(d.theta_cmd, prev)
    assert d.s == 0.0 and d.reason
    monkeypatch.undo()
    d, _ = loop.step(ctl)
    assert d.source == "secondary" and not d.reason  # recovers once the solvers work


@pytest.mark.parametrize(
    "exc",
    [
        TypeError("bad call"),
        AttributeError("no such field"),
        KeyError("missing"),
        NotImplementedError("todo"),
    ],
)
@pytest.mark.parametrize("which", ["primary", "secondary"])
def test_programming_errors_propagate(models, monkeypatch, exc: Exception, which: str) -> None:
    ctl = controller(models)
    loop = Loop(models, duration=20.0)
    fail(getattr(ctl, which), monkeypatch, exc)
    with pytest.raises(type(exc)):
        ctl.step(loop.state, loop.progress)


@pytest.mark.parametrize("broken", ["secondary", "both"])
def test_non_finite_plan_holds_with_reason(models, monkeypatch, broken: str) -> None:
    ctl = controller(models)
    loop = Loop(models, duration=20.0)
    loop.step(ctl)

    def nan_plan(mpc) -> None:
        solve = mpc.solve

        def poisoned(*args, **kwargs):
            sol = solve(*args, **kwargs)
            sol.theta_dot[0, 2] = np.nan
            return sol

        monkeypatch.setattr(mpc, "solve", poisoned)

    nan_plan(ctl.secondary)
    if broken == "both":
        nan_plan(ctl.primary)
    prev = loop.state.theta_cmd.copy()
    d, _ = loop.step(ctl)
    assert d.source == "hold" and d.s == 0.0
    if broken == "secondary":
        assert d.reason == "non-finite command from the secondary plan"
    assert d.reason.startswith("non-finite command from the")
    np.testing.assert_array_equal(d.theta_cmd, prev)
    assert np.all(np.isnan(d.tip_pred))


# ----------------------------------------------------------------------- tip feedback
def test_observer_converges_at_the_gain_rate() -> None:
    d = np.array([1e-3, -2e-3, 0.5e-3])
    model_tip = np.array([0.01, 0.0, 0.045])
    for gain, period in [(0.3, 0.2), (0.6, 0.2), (0.5, 0.6)]:
        obs = TipDisturbanceObserver(ObserverConfig(gain=gain, period=period), dt=DT)
        every = round(period / DT)
        for step in range(30):
            est = obs.update(model_tip + d, model_tip)
            measurements = step // every + 1
            np.testing.assert_allclose(
                d - est, (1 - gain) ** measurements * d, rtol=1e-9, atol=1e-18
            )
        obs.reset()
        np.testing.assert_array_equal(obs.estimate, 0.0)


def test_observer_gain_falls_with_the_model_spread_beyond_the_gate() -> None:
    d, model_tip, gain, gate = np.array([1e-3, -2e-3, 0.5e-3]), np.zeros(3), 0.3, 4e-3
    for spread, expected in [(1e-3, gain), (4e-3, gain), (8e-3, gain / 4), (2e-2, gain / 25)]:
        std = np.array([0.6, 0.8, 0.0]) * spread  # ‖σ_P‖ = spread
        obs = TipDisturbanceObserver(ObserverConfig(gain=gain, sigma_gate=gate), dt=DT)
        np.testing.assert_allclose(
            obs.update(model_tip + d, model_tip, std), expected * d, rtol=1e-12
        )
    off = TipDisturbanceObserver(ObserverConfig(gain=gain, sigma_gate=0.0), dt=DT)
    np.testing.assert_allclose(off.update(d, model_tip, np.full(3, 1.0)), gain * d)
    with pytest.raises(ValueError, match="sigma_gate"):
        TipDisturbanceObserver(ObserverConfig(sigma_gate=-1e-3), dt=DT)


def test_observer_filters_measurement_noise() -> None:
    rng = np.random.default_rng(0)
    d, sigma, gain = np.array([1e-3, -2e-3, 0.5e-3]), 1e-4, 0.3
    obs = TipDisturbanceObserver(ObserverConfig(gain=gain, period=DT), dt=DT)
    est = np.array([obs.update(d + rng.normal(0.0, sigma, 3), np.zeros(3)) for _ in range(4000)])[
        100:
    ]
    np.testing.assert_allclose(est.mean(0), d, atol=2e-5)
    assert est.std(0) == pytest.approx(np.full(3, sigma * np.sqrt(gain / (2 - gain))), rel=0.15)


def test_observer_settings_are_checked() -> None:
    for gain, period in [(0.0, 0.2), (1.5, 0.2), (0.3, 0.3), (0.3, 0.0)]:
        with pytest.raises(ValueError):
            TipDisturbanceObserver(ObserverConfig(gain=gain, period=period), dt=DT)
    assert make_observer("none", ObserverConfig(), DT) is None
    with pytest.raises(ValueError):
        make_observer("camera", ObserverConfig(), DT)
    obs = TipDisturbanceObserver(ObserverConfig(), dt=DT)
    with pytest.raises(ValueError, match="measured tip"):
        obs.update(None, np.zeros(3))


def test_feedback_shifts_the_primary_reference(models, monkeypatch) -> None:
    d_true = np.array([1.0e-3, -0.5e-3, 0.3e-3])
    gain = 0.5
    ctl = controller(models, TipDisturbanceObserver(ObserverConfig(gain=gain), DT))
    calls = record_primary(ctl, monkeypatch)
    loop = Loop(models, duration=20.0)
    for k in range(10):
        loop.state.tip = models.tip_numeric(loop.state.theta)[0] + d_true
        pd, _ = loop.progress.reference(N, DT, ctl.primary.predicted_scaling())
        d, _ = loop.step(ctl)
        est = (1 - (1 - gain) ** (k + 1)) * d_true
        np.testing.assert_allclose(d.disturbance, est, rtol=1e-9)
        np.testing.assert_allclose(calls[-1][0], pd - est, atol=1e-15)
        assert d.source == "secondary", d.secondary_status
    # the model tip of the plan tracks P_d − d̂, so the "true" tip P̃ + d tracks P_d
    np.testing.assert_allclose(d.tip_pred + d.disturbance, d.reference, atol=1e-4)


def test_without_feedback_the_tip_is_ignored(models) -> None:
    a, b = controller(models), controller(models)
    loop_a, loop_b = Loop(models, 4.0), Loop(models, 4.0)
    for _ in range(4):
        loop_b.state.tip = np.array([1.0, 2.0, 3.0])
        da, _ = loop_a.step(a)
        db, _ = loop_b.step(b)
        np.testing.assert_array_equal(da.theta_cmd, db.theta_cmd)
        assert da.s == db.s and np.all(np.isnan(da.disturbance))


def test_pinv_feedback_aims_at_corrected_target(robot, models) -> None:
    d_true = np.array([0.5e-3, 0.2e-3, -0.4e-3])
    ctl = PinvController(
        models, PinvConfig(gain=[2.5], dt=DT), TipDisturbanceObserver(ObserverConfig(gain=1.0), DT)
    )
    plain = PinvController(models, PinvConfig(gain=[2.5], dt=DT))
    prog = PathProgress(make_path(PathConfig(duration=20.0)))
    theta = THETA_NOM.copy()
    tip = models.tip_numeric(theta)[0] + d_true
    d = ctl.step(ControlState(theta, np.zeros(5), theta, tip), prog)
    np.testing.assert_allclose(d.disturbance, d_true, rtol=1e-9)
    target = prog.path.position(0.0)
    expected = theta + DT * plain.velocity(theta, target - d_true, np.zeros(3))
    np.testing.assert_allclose(d.theta_cmd, expected, rtol=1e-12)
    np.testing.assert_allclose(d.reference, target)


# ----------------------------------------------------------------------- pseudo-inverse
def run_pinv(models: ControlModels, cfg: PinvConfig, steps: int) -> tuple[list, int, float]:
    """Kinematic loop from home on the 10 mm circle: (decisions, rejected commands, final
    tip error [m]); a rejected command holds the previous one, as the track loop does."""
    ctl = PinvController(models, cfg)
    prog = PathProgress(make_path("circle10"))
    theta = np.zeros(models.n)
    decisions, rejected = [], 0
    b = models.bounds
    for _ in range(steps):
        d = ctl.step(ControlState(theta.copy(), np.zeros(models.n), theta.copy()), prog)
        decisions.append(d)
        try:
            theta = check_command(
                d.theta_cmd, theta, DT, b.position, b.velocity, models.robot.motor_names
            )
        except CommandRejected:
            rejected += 1
        prog.advance(d.s, DT)
    error = np.linalg.norm(models.tip_numeric(theta)[0] - prog.path.position(prog.tau))
    return decisions, rejected, float(error)


def test_dls_pinv_leaves_the_singular_home_posture(models) -> None:
    _, rejected, error = run_pinv(models, PinvConfig(damping=0.0, clip=False), 20)
    assert rejected >= 19 and error > 5e-3  # the undamped, unclipped law never moves
    decisions, rejected, error = run_pinv(models, PinvConfig(), 75)  # 15 s of the circle
    assert rejected == 0
    clamped = sum(d.clamped for d in decisions)
    assert 0 < clamped < 20  # saturated while leaving home, not while tracking
    assert not any(d.clamped for d in decisions[30:])
    assert error < 2e-4


# ----------------------------------------------------------------------- start posture
def corrected_models(robot: RobotModel) -> ControlModels:
    """P̃ = P_app + P_err with a smooth P_err of a few mm (a stand-in BNN correction)."""
    th = ca.SX.sym("theta", 5)
    p_err = ca.vertcat(2e-3 + 2e-5 * th[0], -1.5e-3 + 1e-4 * th[3], 1e-3 * ca.sin(0.05 * th[1]))
    kin = analytic_bnn(5, p_err, 1e-8 * ca.DM.ones(3) + 0 * th[0], th, "kin")
    x = ca.SX.sym("x", 10)
    dyn = analytic_bnn(10, 0.05 * x[5:], 1e-3 * ca.DM.ones(5) + 0 * x[0], x, "dyn")
    return ControlModels(robot, kin, dyn)


def test_start_posture_puts_the_corrected_tip_on_the_path(robot, capsys) -> None:
    models = corrected_models(robot)
    path = make_path("circle")
    goal = path.position(0.0)
    theta_app = check_workspace(path, robot, 0.0)
    assert np.linalg.norm(models.tip_numeric(theta_app)[0] - goal) > 2e-3  # before: mm off
    theta, residual = start_posture(path, robot, models, theta_app, TrackSettings())
    assert residual == pytest.approx(np.linalg.norm(models.tip_numeric(theta)[0] - goal))
    assert residual < 5e-5 and residual <= TrackSettings().start_tolerance
    assert np.all(np.abs(theta) <= robot.position_bounds)
    # not converged within the iterations: the closest posture, with a warning
    theta1, residual1 = start_posture(
        path, robot, models, theta_app, TrackSettings(start_iterations=1, start_tolerance=1e-12)
    )
    assert residual1 > 1e-12 and residual1 >= residual
    assert capsys.readouterr().err.startswith("warning: start posture")
