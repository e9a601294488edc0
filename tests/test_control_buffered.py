"""BufferedFunction: the zero-copy evaluation gives the values of a plain CasADi call."""

import casadi as ca
import numpy as np
import pytest

from himpc_cli.control.buffered import BufferedFunction


def test_values_match_plain_call_with_sparse_output_densified() -> None:
    x, y = ca.SX.sym("x", 3), ca.SX.sym("y", 2, 2)
    f = ca.Function(
        "f",
        [x, y],
        [ca.diag(x), ca.sin(x) * ca.trace(y), ca.mtimes(y, x[:2])],
        ["x", "y"],
        ["d", "s", "m"],
    )
    fb = BufferedFunction(f)
    rng = np.random.default_rng(0)
    for _ in range(3):
        xv, yv = rng.normal(size=3), rng.normal(size=(2, 2))
        ref = [np.asarray(o) for o in f(xv, yv)]
        got = fb(xv, y=yv)
        assert got[0].shape == (3, 3) and got[1].shape == (3,)
        np.testing.assert_array_equal(got[0], ref[0])
        np.testing.assert_array_equal(got[1], ref[1].ravel())
        np.testing.assert_array_equal(got[2], ref[2].ravel())


def test_conic_stats_report_an_infeasible_qp() -> None:
    qp = BufferedFunction(
        ca.conic(
            "q",
            "daqp",
            {"h": ca.Sparsity.dense(2, 2), "a": ca.Sparsity.dense(1, 2)},
            {"error_on_fail": False},
        )
    )
    args = dict(h=np.eye(2), g=np.ones(2), a=np.ones((1, 2)), lbx=-np.ones(2), ubx=np.ones(2))
    x = qp(**args, lba=np.array([1.0]), uba=np.array([1.0]))[0]
    assert qp.stats()["success"]
    np.testing.assert_allclose(x, [0.5, 0.5], atol=1e-9)
    qp(**args, lba=np.array([5.0]), uba=np.array([5.0]))
    assert not qp.stats()["success"]


def test_sparse_input_is_refused() -> None:
    x = ca.SX.sym("x", ca.Sparsity.diag(2))
    with pytest.raises(ValueError, match="sparse"):
        BufferedFunction(ca.Function("g", [x], [ca.sum1(ca.sum2(x))]))
