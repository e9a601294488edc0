"""Parity of the exact CasADi export with the torch linearised predictive (float64)."""

from __future__ import annotations

import casadi
import numpy as np
import pytest
import torch

from himpc_cli.bnn import BNNSpec, TrainConfig, evaluate_casadi, train_bnn_group
from himpc_cli.bnn.predictive import predict_linearised_torch
from himpc_cli.bnn.synthetic import smooth_regression

RTOL = 1e-8


@pytest.fixture(scope="module", params=["one_hidden", "two_hidden"])
def trained(request: pytest.FixtureRequest):
    rng = np.random.default_rng(3)
    if request.param == "one_hidden":
        spec = BNNSpec(4, (12,), 3, noise_var=(1e-4, 4e-4, 9e-4))
    else:
        spec = BNNSpec(5, (10, 6), 2, noise_var=2.5e-3)
    x, _, y = smooth_regression(600, spec.n_inputs, spec.n_networks, 0.03, rng, low=-2, high=3)
    y = y * np.arange(1, spec.n_networks + 1) + 5.0  # non-trivial output normalisation
    cfg = TrainConfig(max_epochs=15, batch_size=128, progress=False)
    return train_bnn_group(x, y, spec, cfg, seed=1)


def _points(tb, rng: np.random.Generator, n: int, scale: float) -> np.ndarray:
    """Random inputs at ``scale`` times the training range around its centre."""
    centre = tb.x_mean
    half = np.sqrt(3.0) * tb.x_std  # half-width of the uniform training range
    return centre + scale * half * rng.uniform(-1.0, 1.0, size=(n, tb.n_inputs))


def _assert_rel(a: np.ndarray, b: np.ndarray, what: str) -> None:
    """Agreement relative to the scale of the quantity: max |a - b| <= RTOL * max |b|.

    (Gradient entries can be ~0, where an elementwise relative error is meaningless.)
    """
    err = np.max(np.abs(a - b)) / np.max(np.abs(b))
    assert err <= RTOL, f"{what}: relative error {err:.2e} > {RTOL:g}"


@pytest.mark.parametrize("scale", [0.8, 4.0])
def test_mean_and_variance_parity(trained, scale: float) -> None:
    rng = np.random.default_rng(10)
    x = _points(trained, rng, 40, scale)
    cas = trained.to_casadi()
    mean_c = evaluate_casadi(cas.mean, x)
    var_c = evaluate_casadi(cas.var, x)
    with torch.no_grad():
        mean_t, var_t, _ = predict_linearised_torch(trained, torch.as_tensor(x))
    # elementwise relative check on every output
    np.testing.assert_allclose(mean_c, mean_t.numpy(), rtol=RTOL, atol=0)
    np.testing.assert_allclose(var_c, var_t.numpy(), rtol=RTOL, atol=0)
    m2, v2 = cas.mean_var(x[0])
    np.testing.assert_allclose(np.asarray(m2).ravel(), mean_t[0].numpy(), rtol=RTOL, atol=0)
    np.testing.assert_allclose(np.asarray(v2).ravel(), var_t[0].numpy(), rtol=RTOL, atol=0)


@pytest.mark.parametrize("scale", [0.8, 4.0])
def test_input_gradient_parity(trained, scale: float) -> None:
    rng = np.random.default_rng(11)
    x = _points(trained, rng, 8, scale)
    cas = trained.to_casadi()
    xs = casadi.SX.sym("x", trained.n_inputs)
    jac_mean = casadi.Function("jm", [xs], [casadi.jacobian(cas.mean(xs), xs)])
    jac_var = casadi.Function("jv", [xs], [casadi.jacobian(cas.var(xs), xs)])
    for xi in x:
        xt = torch.as_tensor(xi)
        jm_t = torch.autograd.functional.jacobian(
            lambda v: predict_linearised_torch(trained, v[None, :])[0][0], xt
        ).numpy()
        jv_t = torch.autograd.functional.jacobian(
            lambda v: predict_linearised_torch(trained, v[None, :])[1][0], xt
        ).numpy()
        _assert_rel(np.asarray(jac_mean(xi)), jm_t, "d mean / dx")
        _assert_rel(np.asarray(jac_var(xi)), jv_t, "d var / dx")


def test_functions_are_sx_of_x_only_and_codegen(trained, tmp_path) -> None:
    cas = trained.to_casadi()
    for fn in (cas.mean, cas.var, cas.mean_var):
        assert fn.is_a("SXFunction")
        assert fn.n_in() == 1
        assert fn.size_in(0) == (trained.n_inputs, 1)
        assert fn.size_out(0) == (trained.n_networks, 1)
        assert not fn.has_free()
    cg = casadi.CodeGenerator("bnn_export_test.c")
    cg.add(cas.mean_var)
    out = cg.generate(str(tmp_path) + "/")
    assert (tmp_path / "bnn_export_test.c").stat().st_size > 0, out
