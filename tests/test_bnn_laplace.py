"""Laplace / GGN posterior: evidence fixed point vs Bayesian linear regression, closed-form
Jacobian, torch vs CasADi parity (exact and truncated), growth off the data, artifacts,
bad input."""

from __future__ import annotations

import dataclasses
import json

import casadi
import numpy as np
import pytest
import torch

from himpc_cli.bnn import (
    BNNSpec,
    LaplaceSettings,
    TrainConfig,
    TrainedBNN,
    TrainingCurves,
    evaluate_casadi,
    fit_laplace,
    train_bnn_group,
)
from himpc_cli.bnn.functional import TORCH_OPS, mlp_forward, unflatten_torch
from himpc_cli.bnn.predictive import mean_and_gradient, predict_linearised_torch
from himpc_cli.errors import UserError

RTOL = 1e-8


# ------------------------------------------------------------------ helpers
def _linear_bnn(w: np.ndarray, b: float, noise_var: float) -> TrainedBNN:
    """A one-output linear 'network' y = x w + b in identity normalisation."""
    n_in = w.size
    spec = BNNSpec(n_in, (), 1, noise_var=noise_var)
    empty = np.zeros((0, 1))
    return TrainedBNN(
        spec=spec,
        train_cfg=TrainConfig(),
        w_mu=[w.reshape(1, n_in, 1)],
        w_sigma=[np.full((1, n_in, 1), 0.1)],
        b_mu=[np.array([[b]])],
        b_sigma=[np.array([[0.1]])],
        x_mean=np.zeros(n_in),
        x_std=np.ones(n_in),
        y_mean=np.zeros(1),
        y_std=np.ones(1),
        noise_var=np.array([noise_var]),
        curves=TrainingCurves(empty, empty, empty, empty),
        best_epoch=np.zeros(1, int),
        seed=0,
    )


def _blr_evidence(
    phi: np.ndarray, y: np.ndarray, alpha: float, beta: float
) -> tuple[float, np.ndarray, np.ndarray]:
    """Bayesian linear regression: (log evidence, posterior mean m_N, covariance S_N)."""
    n, p = phi.shape
    a = beta * phi.T @ phi + alpha * np.eye(p)
    s = np.linalg.inv(a)
    m = beta * s @ phi.T @ y
    e = 0.5 * beta * np.sum((y - phi @ m) ** 2) + 0.5 * alpha * m @ m
    log_z = (
        0.5 * p * np.log(alpha)
        + 0.5 * n * np.log(beta)
        - e
        - 0.5 * np.linalg.slogdet(a)[1]
        - 0.5 * n * np.log(2 * np.pi)
    )
    return float(log_z), m, s


@pytest.fixture(scope="module")
def data_1d():
    rng = np.random.default_rng(4)
    x = rng.uniform(-1, 1, size=(400, 2))
    y = np.stack([np.sin(2 * x[:, 0]) + 0.5 * x[:, 1], np.cos(x[:, 0] * x[:, 1])], 1)
    return x, y + 0.05 * rng.normal(size=y.shape)


@pytest.fixture(scope="module")
def fitted(data_1d) -> TrainedBNN:
    x, y = data_1d
    spec = BNNSpec(2, (8, 6), 2, noise_var=0.05**2, output_names=("a", "b"))
    cfg = TrainConfig(max_epochs=60, batch_size=64, progress=False)
    return fit_laplace(train_bnn_group(x, y, spec, cfg, seed=3), x, y)


# ---------------------------------------------------------- evidence (exact case)
def test_evidence_fixed_point_matches_bayesian_linear_regression() -> None:
    rng = np.random.default_rng(0)
    n, n_in, beta = 60, 3, 1 / 0.2**2
    x = rng.normal(size=(n, n_in))
    y = x @ np.array([0.7, -0.3, 0.05]) + 0.2 + 0.2 * rng.normal(size=n)
    phi = np.hstack([x, np.ones((n, 1))])  # functional.py order: W rows, then b
    # joint fixed point of BLR: alpha = gamma(alpha) / ||m_N(alpha)||^2
    alpha = 1.0
    lam = np.linalg.eigvalsh(beta * phi.T @ phi)
    for _ in range(2000):
        _, m, _ = _blr_evidence(phi, y, alpha, beta)
        alpha = np.sum(lam / (lam + alpha)) / (m @ m)
    log_z, m, s = _blr_evidence(phi, y, alpha, beta)
    gamma = np.sum(lam / (lam + alpha))
    # the analytic evidence is maximal there
    for f in (0.98, 1.02):
        assert _blr_evidence(phi, y, alpha * f, beta)[0] < log_z
    tb = fit_laplace(
        _linear_bnn(m[:n_in], m[n_in], 1 / beta),
        x,
        y[:, None],
        LaplaceSettings(tolerance=1e-12, max_iterations=1000),
    )
    lap = tb.laplace
    assert lap is not None
    np.testing.assert_allclose(lap.alpha, [alpha], rtol=1e-8)
    np.testing.assert_allclose(lap.gamma, [gamma], rtol=1e-8)
    np.testing.assert_allclose(lap.log_evidence, [log_z], rtol=1e-10)
    np.testing.assert_allclose(lap.covariance(0), s, rtol=1e-7, atol=1e-12)
    xt = rng.normal(size=(7, n_in)) * 3
    phit = np.hstack([xt, np.ones((7, 1))])
    var = 1 / beta + np.einsum("ij,jk,ik->i", phit, s, phit)
    pred = tb.predict(xt, "laplace")
    np.testing.assert_allclose(pred.var[:, 0], var, rtol=1e-10)
    np.testing.assert_allclose(pred.mean[:, 0], phit @ m, rtol=1e-12)
    assert tb.info["laplace"]["gamma"] == pytest.approx([gamma])


# ------------------------------------------------------- closed form vs jacrev
def test_closed_form_gradient_and_covariance_match_reference(fitted, data_1d) -> None:
    x, _ = data_1d
    xn = torch.as_tensor((x[:50] - fitted.x_mean) / fitted.x_std)
    mu, _ = fitted.torch_layers()
    _, g = mean_and_gradient(xn, mu)
    lap = fitted.laplace
    for e in range(2):
        w_star = torch.as_tensor(fitted.flat_params(e)[0])

        def f(w, xi):
            return mlp_forward(xi[None, :], unflatten_torch(w, fitted.spec.layer_sizes), TORCH_OPS)[
                0, 0
            ]

        ref = torch.func.vmap(torch.func.jacrev(f), in_dims=(None, 0))(w_star, xn)
        np.testing.assert_allclose(g[e].numpy(), ref.numpy(), rtol=1e-10, atol=1e-13)
    # A = beta J^T J + alpha I from jacrev over all rows, inverted directly
    xn_all = torch.as_tensor((x - fitted.x_mean) / fitted.x_std)
    _, g_all = mean_and_gradient(xn_all, mu)
    for e in range(2):
        beta = 1 / fitted.noise_var_norm[e]
        j = g_all[e].numpy()
        a = beta * j.T @ j + lap.alpha[e] * np.eye(j.shape[1])
        np.testing.assert_allclose(
            lap.covariance(e),
            np.linalg.inv(a),
            rtol=1e-6,
            atol=1e-4 * np.abs(np.linalg.inv(a)).max(),
        )
        assert 0 < lap.gamma[e] < j.shape[1]
        assert lap.iterations[e] >= 1


# ------------------------------------------------------------- CasADi parity
def _points(tb: TrainedBNN, scale: float, n: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return tb.x_mean + scale * tb.x_std * rng.uniform(-1.7, 1.7, size=(n, tb.n_inputs))


@pytest.mark.parametrize("scale", [0.8, 4.0])
def test_exact_casadi_parity(fitted, scale: float) -> None:
    x = _points(fitted, scale, 30, 1)
    cas = fitted.to_casadi("laplace", rank=fitted.spec.n_params)
    with torch.no_grad():
        mean_t, var_t, _ = predict_linearised_torch(fitted, torch.as_tensor(x), "laplace")
    np.testing.assert_allclose(evaluate_casadi(cas.mean, x), mean_t.numpy(), rtol=RTOL, atol=0)
    np.testing.assert_allclose(evaluate_casadi(cas.var, x), var_t.numpy(), rtol=RTOL, atol=0)
    xs = casadi.MX.sym("x", fitted.n_inputs)
    jac = casadi.Function("jv", [xs], [casadi.jacobian(cas.var(xs), xs)])
    for xi in x[:6]:
        jt = torch.autograd.functional.jacobian(
            lambda v: predict_linearised_torch(fitted, v[None, :], "laplace")[1][0],
            torch.as_tensor(xi),
        ).numpy()
        err = np.max(np.abs(np.asarray(jac(xi)) - jt)) / np.max(np.abs(jt))
        assert err <= RTOL, err
    # an SX problem can call it (expands to SX)
    sx = casadi.SX.sym("x", fitted.n_inputs)
    f = casadi.Function("f", [sx], [cas.var(sx)])
    assert f.is_a("SXFunction")
    np.testing.assert_allclose(np.asarray(f(x[0])).ravel(), var_t[0].numpy(), rtol=RTOL)


def test_truncated_form_within_reported_bound(fitted, data_1d) -> None:
    x, _ = data_1d  # 400 rows <= CHECK_ROWS: the report's training check points are these
    lap = fitted.laplace
    p = fitted.spec.n_params
    exact = fitted.to_casadi("laplace", rank=p)
    trunc = fitted.to_casadi("laplace")
    assert np.all(lap.rank < p)
    epi_exact = evaluate_casadi(exact.var, x) - fitted.noise_var
    rel = (evaluate_casadi(trunc.var, x) - fitted.noise_var - epi_exact) / epi_exact
    bound = np.asarray(lap.report["max_rel_err_epistemic"]["train"])
    assert np.all(rel >= -1e-9)  # never below the exact variance
    assert np.all(rel.max(axis=0) <= bound + 1e-9), (rel.max(axis=0), bound)
    assert np.all(bound <= LaplaceSettings().rank_tolerance)
    far = _points(fitted, 6.0, 50, 2)
    epi_far = evaluate_casadi(exact.var, far) - fitted.noise_var
    assert np.all(evaluate_casadi(trunc.var, far) - fitted.noise_var >= epi_far * (1 - 1e-9))
    # lower rank, larger error; zero rank is the prior variance alpha^-1 ||g||^2
    low = fitted.to_casadi("laplace", rank=1)
    rel_low = (evaluate_casadi(low.var, x) - fitted.noise_var - epi_exact) / epi_exact
    assert np.all(rel_low.max(axis=0) > rel.max(axis=0))


# ------------------------------------------------------- growth off the data
def test_laplace_variance_grows_away_from_data() -> None:
    rng = np.random.default_rng(7)
    x = rng.uniform(-1, 1, size=(300, 1))
    y = np.sin(3 * x) + 0.05 * rng.normal(size=x.shape)
    spec = BNNSpec(1, (16,), 1, noise_var=0.05**2)
    tb = fit_laplace(
        train_bnn_group(
            x, y, spec, TrainConfig(max_epochs=150, batch_size=64, progress=False), seed=0
        ),
        x,
        y,
    )
    dist = np.array([0.0, 0.5, 1.0, 1.5, 2.5, 4.0, 6.0])
    for side in (1.0, -1.0):
        pts = side * (1.0 + dist)[:, None]
        sig = np.sqrt(tb.predict(pts, "laplace").epistemic_var[:, 0])
        assert np.all(np.diff(sig) > 0), sig
        inside = np.sqrt(
            tb.predict(np.linspace(-0.9, 0.9, 20)[:, None], "laplace").epistemic_var
        ).max()
        assert sig[-1] > 10 * inside
        mf = np.sqrt(tb.predict(pts, "meanfield").epistemic_var[:, 0])
        assert sig[-1] / sig[0] > mf[-1] / mf[0]


# ------------------------------------------------------------- serialisation
def _round_trip(tb: TrainedBNN) -> TrainedBNN:
    arrays, meta = tb.to_state()
    return TrainedBNN.from_state(
        {k: np.array(v) for k, v in arrays.items()}, json.loads(json.dumps(meta))
    )


def test_round_trip_keeps_both_posteriors(fitted) -> None:
    tb = dataclasses.replace(fitted, default_posterior="laplace")
    tb2 = _round_trip(tb)
    assert tb2.posteriors == ("meanfield", "laplace") and tb2.default_posterior == "laplace"
    x = _points(tb, 3.0, 10, 5)
    for post in ("meanfield", "laplace", None):
        np.testing.assert_array_equal(tb2.predict(x, post).var, tb.predict(x, post).var)
    np.testing.assert_array_equal(tb2.predict(x).var, tb.predict(x, "laplace").var)
    np.testing.assert_array_equal(tb2.laplace.rank, tb.laplace.rank)
    assert tb2.laplace.report == tb.laplace.report


def test_version_1_artifact_loads_as_meanfield_only(fitted) -> None:
    arrays, meta = dataclasses.replace(fitted, laplace=None).to_state()
    meta = json.loads(json.dumps(meta))
    meta["format_version"] = 1
    del meta["default_posterior"], meta["laplace"]
    tb = TrainedBNN.from_state(arrays, meta)
    assert tb.laplace is None and tb.posteriors == ("meanfield",)
    x = _points(fitted, 1.0, 5, 0)
    np.testing.assert_array_equal(tb.predict(x).var, fitted.predict(x, "meanfield").var)
    with pytest.raises(ValueError, match="posterior 'laplace' is not stored"):
        tb.predict(x, "laplace")
    with pytest.raises(ValueError, match="posterior 'laplace' is not stored"):
        tb.to_casadi("laplace")


def _corrupt(tb: TrainedBNN, edit) -> str:
    arrays, meta = tb.to_state()
    meta = json.loads(json.dumps(meta))
    edit(arrays, meta)
    with pytest.raises(ValueError) as exc:
        TrainedBNN.from_state(arrays, meta)
    assert "\n" not in str(exc.value)
    return str(exc.value)


def test_corrupt_laplace_arrays_are_rejected(fitted) -> None:
    def skew(a, m):
        a["laplace.eigvecs"][1, 0, 0] += 1e-3

    assert "'laplace.eigvecs' of network 1 is not orthonormal" in _corrupt(fitted, skew)

    def neg_alpha(a, m):
        a["laplace.alpha"][0] = -1.0

    assert "'laplace.alpha' must be strictly positive" in _corrupt(fitted, neg_alpha)
    assert "missing array 'laplace.gamma'" in _corrupt(fitted, lambda a, m: a.pop("laplace.gamma"))

    def neg_eig(a, m):
        a["laplace.ggn_eigvals"][0, 3] = -2.0

    assert "'laplace.ggn_eigvals' must be non-negative" in _corrupt(fitted, neg_eig)

    def bad_default(a, m):
        m["default_posterior"] = "laplace"
        m["laplace"] = None
        for k in [k for k in a if k.startswith("laplace.")]:
            a.pop(k)

    assert "bad default_posterior 'laplace'" in _corrupt(fitted, bad_default)
    assert "bad default_posterior 'mc'" in _corrupt(
        fitted, lambda a, m: m.__setitem__("default_posterior", "mc")
    )


# ------------------------------------------------------------------ bad input
def test_bad_input(fitted, data_1d) -> None:
    x, y = data_1d
    base = dataclasses.replace(fitted, laplace=None)
    with pytest.raises(ValueError, match="did not converge in 1 iterations") as exc:
        fit_laplace(base, x, y, LaplaceSettings(max_iterations=1, tolerance=1e-14))
    assert "network 'a'" in str(exc.value) and "\n" not in str(exc.value)
    bad = x.copy()
    bad[3, 1] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        fit_laplace(base, bad, y)
    with pytest.raises(ValueError, match="prior_precision_init"):
        fit_laplace(base, x, y, LaplaceSettings(prior_precision_init=0.0))
    with pytest.raises(ValueError, match="unknown posterior 'mc'"):
        fitted.predict(x[:2], "mc")
    with pytest.raises(ValueError, match="unknown posterior 'mc'"):
        fitted.to_casadi("mc")
    with pytest.raises(ValueError, match="posterior 'laplace' is not stored"):
        dataclasses.replace(base, default_posterior="laplace")


def test_control_models_refuse_missing_laplace(fitted) -> None:
    from himpc_cli.models.artifact import LearnedGroup, LearnedModel
    from himpc_cli.models.columns import GroupColumns
    from himpc_cli.robot.config import RobotConfig
    from himpc_cli.robot.model import RobotModel
    from himpc_cli.tracking.setup import control_models

    old = dataclasses.replace(fitted, laplace=None)
    cols = GroupColumns(inputs=["u", "v"], targets=["a", "b"], baseline=[])
    model = LearnedModel(
        "md-old", {"kinematic": LearnedGroup(old, cols), "dynamic": LearnedGroup(old, cols)}
    )
    with pytest.raises(
        UserError, match="md-old, kinematic group: posterior 'laplace' is not stored"
    ):
        control_models(model, RobotModel(RobotConfig()), "laplace")


def test_unknown_posterior_fails_validation(tmp_path) -> None:
    from cli_helpers import assert_user_error, himpc

    assert_user_error(
        himpc("train-bnn", "bnn.posterior=mc", f"paths.root={tmp_path}"), "bnn.posterior", "'mc'"
    )
    assert_user_error(
        himpc("track", "posterior=mean", f"paths.root={tmp_path}"), "posterior", "'mean'"
    )
    assert_user_error(
        himpc("train-bnn", "bnn.laplace.rank=-3", f"paths.root={tmp_path}"), "bnn.laplace.rank"
    )
    assert not any(tmp_path.iterdir())


@pytest.mark.parametrize(
    "posterior,rank", [("meanfield", None), ("laplace", 10**6), ("laplace", 5)]
)
def test_variance_gauss_newton_hessian(fitted, posterior: str, rank) -> None:
    """var_hessian_gn = 2 s² Jᵀ Σ J with J = ∂g/∂x by central differences of the weight
    gradient and Σ the posterior's covariance as a dense matrix; positive semidefinite."""
    from himpc_cli.bnn.casadi_export import feature_function

    cas = fitted.to_casadi(posterior, rank=rank)
    n, lap = fitted.n_inputs, fitted.laplace
    for xi in _points(fitted, 2.0, 3, 7):
        h = np.asarray(cas.var_hessian_gn(xi))
        for e in range(fitted.n_networks):
            feat = feature_function(fitted, e)
            xs = xi + 1e-6 * np.vstack([np.eye(n), -np.eye(n)])
            gs = [np.asarray(feat(((v - fitted.x_mean) / fitted.x_std)[None, :])[1]) for v in xs]
            jac = np.hstack([(gs[i] - gs[n + i]) / 2e-6 for i in range(n)])
            if posterior == "meanfield":
                sigma = np.diag(fitted.flat_params(e)[1])
            elif rank >= lap.n_params:
                f = lap.cov_factor(e)
                sigma = f @ f.T
            else:
                m = lap.data_factor(e, rank)
                sigma = np.eye(lap.n_params) / lap.alpha[e] - m @ m.T
            ref = 2 * fitted.y_std[e] ** 2 * jac.T @ sigma @ jac
            block = h[:, e * n : (e + 1) * n]
            np.testing.assert_allclose(block, ref, rtol=1e-5, atol=1e-8 * np.abs(ref).max())
            assert np.linalg.eigvalsh(0.5 * (block + block.T)).min() >= -1e-10 * np.abs(ref).max()


@pytest.mark.parametrize(
    "posterior,rank", [("meanfield", None), ("laplace", 10**6), ("laplace", 5), ("laplace", 0)]
)
def test_batched_variance_matches_the_per_point_function(fitted, posterior: str, rank) -> None:
    """``var_batch`` (numeric, the covariance form in numpy) equals ``var`` at every
    point, on and far off the data, for every posterior form."""
    cas = fitted.to_casadi(posterior, rank=rank)
    for scale, n in [(0.8, 10), (6.0, 7)]:
        x = _points(fitted, scale, n, 11)
        np.testing.assert_allclose(
            cas.var_batch(x.T).T, evaluate_casadi(cas.var, x), rtol=1e-10, atol=0
        )


@pytest.mark.parametrize(
    "posterior,rank", [("meanfield", None), ("laplace", 10**6), ("laplace", 5)]
)
def test_batched_variance_derivatives_match_casadi(fitted, posterior: str, rank) -> None:
    """``var_batch.derivatives`` gives var, its x-gradient (CasADi AD of ``var``) and the
    Gauss-Newton Hessian (``var_hessian_gn``) at every point, on and off the data."""
    cas = fitted.to_casadi(posterior, rank=rank)
    x_sym = casadi.MX.sym("x", fitted.n_inputs)
    grad = casadi.Function("grad", [x_sym], [casadi.jacobian(cas.var(x_sym), x_sym)])
    n_in = fitted.n_inputs
    for scale, n in [(0.8, 10), (6.0, 7)]:
        x = _points(fitted, scale, n, 13)
        var, dvar, hess = cas.var_batch.derivatives(x.T)
        assert var.shape == (fitted.n_networks, n) and dvar.shape == (fitted.n_networks, n, n_in)
        np.testing.assert_allclose(var.T, evaluate_casadi(cas.var, x), rtol=1e-10, atol=0)
        for s in range(n):
            ref_grad = np.asarray(grad(x[s]))
            np.testing.assert_allclose(
                dvar[:, s, :], ref_grad, rtol=1e-8, atol=1e-10 * np.abs(ref_grad).max()
            )
            ref_h = np.asarray(cas.var_hessian_gn(x[s]))
            for e in range(fitted.n_networks):
                block = ref_h[:, e * n_in : (e + 1) * n_in]
                np.testing.assert_allclose(
                    hess[e, s], block, rtol=1e-8, atol=1e-10 * np.abs(block).max()
                )


def test_batched_mean_hessian_matches_casadi(fitted) -> None:
    """``var_batch.mean_hessian`` (the closed-form input Hessian of the two-hidden-layer
    networks, in numpy) equals CasADi's Hessian of ``mean``, on and off the data."""
    cas = fitted.to_casadi("meanfield")
    x_sym = casadi.SX.sym("x", fitted.n_inputs)
    mean = cas.mean(x_sym)
    hess = casadi.Function(
        "mean_dxx",
        [x_sym],
        [casadi.vertcat(*[casadi.hessian(mean[e], x_sym)[0] for e in range(fitted.n_networks)])],
    )
    for scale, n in [(0.8, 6), (6.0, 5)]:
        x = _points(fitted, scale, n, 23)
        got = cas.var_batch.mean_hessian(x.T)
        assert got.shape == (fitted.n_networks, n, fitted.n_inputs, fitted.n_inputs)
        for s in range(n):
            ref = np.asarray(hess(x[s])).reshape(fitted.n_networks, fitted.n_inputs, -1)
            assert np.abs(ref).max() > 1e-6
            np.testing.assert_allclose(got[:, s], ref, rtol=1e-9, atol=1e-12 * np.abs(ref).max())


@pytest.mark.parametrize("posterior,rank", [("meanfield", None), ("laplace", 5)])
def test_batched_mean_and_jacobian_match_casadi(fitted, posterior: str, rank) -> None:
    """``var_batch.mean_jacobian_var`` (the shared network definition on numpy) gives the
    mean, its x-Jacobian (CasADi AD of ``mean``) and var, on and off the data."""
    cas = fitted.to_casadi(posterior, rank=rank)
    x_sym = casadi.SX.sym("x", fitted.n_inputs)
    jac = casadi.Function("mean_dx", [x_sym], [casadi.jacobian(cas.mean(x_sym), x_sym)])
    for scale, n in [(0.8, 10), (6.0, 7)]:
        x = _points(fitted, scale, n, 17)
        mean, dmean, var = cas.var_batch.mean_jacobian_var(x.T)
        np.testing.assert_allclose(mean.T, evaluate_casadi(cas.mean, x), rtol=1e-12, atol=1e-14)
        np.testing.assert_allclose(var.T, evaluate_casadi(cas.var, x), rtol=1e-10, atol=0)
        for s in range(n):
            ref = np.asarray(jac(x[s]))
            np.testing.assert_allclose(
                dmean[:, s, :], ref, rtol=1e-10, atol=1e-12 * np.abs(ref).max()
            )
