"""The trust-region SQP's step extrapolation (``solver.trust_extrapolation``, sqp.py): a QP
model whose curvature is larger than the function's makes full steps fall short and the
iterates creep at a linear rate; doubling the accepted step while the merit decreases
converges within a few iterations."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from himpc_cli.control.config import SolverConfig
from himpc_cli.control.sqp import EXTRAPOLATION_RATIO, GaussNewtonSQP, LsqProblem
from himpc_cli.control.status import SolveStatus

TRUE_MINIMUM = np.array([1.0, -2.0])


def _overcurved_problem(extra: float) -> LsqProblem:
    """min ½‖x − x*‖² (Hessian I) s.t. −100 ≤ x₀ + x₁ ≤ 100, with ``extra`` I added to the
    QP model's Hessian by the curvature callback (a convexified second-order term that is
    too large, as the secondary's variance curvature along the self-motions)."""
    x = ca.SX.sym("x", 2)
    return LsqProblem(
        x,
        ca.SX.sym("p", 0),
        x - ca.DM(TRUE_MINIMUM),
        ca.vertcat(x[0] + x[1]),
        -50.0 * np.ones(2),
        50.0 * np.ones(2),
        np.array([-100.0]),
        np.array([100.0]),
        curvature=lambda xv, p, lam: extra * np.eye(2),
    )


def _solve(doublings: int, extra: float = 3.0, iterations: int = 12):
    cfg = SolverConfig(
        max_iterations=iterations,
        globalisation="trust_region",
        trust_radius=100.0,
        trust_extrapolation=doublings,
    )
    trace: list[dict] = []
    res = GaussNewtonSQP(_overcurved_problem(extra), cfg).solve(
        np.array([30.0, 30.0]), np.zeros(0), trace=trace
    )
    return res, trace


def test_an_overcurved_model_creeps_without_extrapolation() -> None:
    """Model Hessian 4 I on a unit-Hessian cost: each step removes a quarter of the error
    (ratio 7/4 of the predicted decrease), and the solve ends at its iteration limit."""
    res, trace = _solve(0)
    assert res.status is SolveStatus.MAX_ITER, res
    ratios = [e["ratio"] for e in trace if "ratio" in e]
    assert min(ratios) > EXTRAPOLATION_RATIO
    assert np.linalg.norm(res.x - TRUE_MINIMUM) > 1e-2


@pytest.mark.parametrize("doublings", [2, 3])
def test_extrapolation_doubles_the_step_and_converges(doublings: int) -> None:
    """With doublings the first iteration lands on the minimiser (x + 4d is the Newton step
    of the unit Hessian; 8d overshoots and is not taken) and the solve converges."""
    res, trace = _solve(doublings)
    assert res.status is SolveStatus.CONVERGED, res
    assert res.iterations <= 3, trace
    assert trace[0]["extrapolation"] == 4.0
    np.testing.assert_allclose(res.x, TRUE_MINIMUM, atol=1e-6)


def test_a_model_of_the_right_curvature_is_never_extrapolated() -> None:
    """Exact model (no extra curvature): the ratio is 1, no trial beyond the step."""
    res, trace = _solve(3, extra=0.0)
    assert res.status is SolveStatus.CONVERGED, res
    assert not any("extrapolation" in e for e in trace)


def test_extrapolation_stays_in_the_trust_region() -> None:
    """A doubled step beyond Δ is never tried: with Δ₀ = 20 and a first step of 8 (∞-norm),
    the first iteration takes 2d (16) but not 4d (32)."""
    cfg = SolverConfig(
        max_iterations=30,
        globalisation="trust_region",
        trust_radius=20.0,
        trust_extrapolation=3,
    )
    trace: list[dict] = []
    GaussNewtonSQP(_overcurved_problem(3.0), cfg).solve(
        np.array([30.0, 30.0]), np.zeros(0), trace=trace
    )
    first = trace[0]
    assert first["step"] == pytest.approx(8.0)
    assert first["extrapolation"] == 2.0
