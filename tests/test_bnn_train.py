"""Training: noise floor, reproducibility, curves, learned noise, input validation."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from himpc_cli.bnn import BNNSpec, TrainConfig, check_finite, train_bnn_group
from himpc_cli.bnn.synthetic import smooth_regression

NOISE = 0.05
FAST = TrainConfig(max_epochs=150, batch_size=128, lr=2e-2, patience=20, progress=False)


@pytest.fixture(scope="module")
def data():
    rng = np.random.default_rng(0)
    x, f, y = smooth_regression(3000, 3, 2, NOISE, rng)
    y = y * np.array([1.0, 10.0])  # second output in other units: noise std 0.5
    f = f * np.array([1.0, 10.0])
    return x, f, y


@pytest.fixture(scope="module")
def trained(data):
    x, _, y = data
    spec = BNNSpec(3, (16,), 2, noise_var=(NOISE**2, (10 * NOISE) ** 2))
    return train_bnn_group(x[:2400], y[:2400], spec, FAST, seed=7)


def test_reaches_noise_floor(trained, data) -> None:
    x, _, y = data
    pred = trained.predict(x[2400:])
    noise_std = np.array([NOISE, 10 * NOISE])
    ratio = np.sqrt(np.mean((pred.mean - y[2400:]) ** 2, axis=0)) / noise_std
    assert np.all(ratio < 1.15), ratio
    assert pred.mean.shape == (600, 2) and pred.var.shape == (600, 2)
    # predictive variance is the noise floor plus a small positive epistemic part
    assert np.all(pred.var > trained.noise_var) and np.all(pred.epistemic_var > 0)
    np.testing.assert_allclose(trained.noise_var, noise_std**2)


def test_curves_and_info(trained) -> None:
    c = trained.curves
    n_ep = trained.info["epochs_run"]
    for name in c.NAMES:
        assert getattr(c, name).shape == (n_ep, 2)
    assert np.all(np.isfinite(c.val_rmse))
    assert c.train_elbo[-1].mean() > c.train_elbo[0].mean()
    np.testing.assert_allclose(c.train_elbo, -(c.train_nll + c.train_kl))
    # restored weights are the best-val ones (up to the min_delta improvement threshold)
    best = c.val_rmse[trained.best_epoch, [0, 1]]
    assert np.all(best <= c.val_rmse.min(axis=0) * (1 + FAST.min_delta) ** 2)
    np.testing.assert_allclose(trained.info["best_val_rmse"], best)
    assert trained.info["n_train"] + trained.info["n_val"] == 2400


def test_reproducible_with_seed(data) -> None:
    x, _, y = data
    spec = BNNSpec(3, (8,), 2, noise_var=(NOISE**2, (10 * NOISE) ** 2))
    cfg = dataclasses.replace(FAST, max_epochs=5)
    a = train_bnn_group(x[:800], y[:800], spec, cfg, seed=3)
    b = train_bnn_group(x[:800], y[:800], spec, cfg, seed=3)
    c = train_bnn_group(x[:800], y[:800], spec, cfg, seed=4)
    for wa, wb, wc in zip(a.w_mu, b.w_mu, c.w_mu, strict=True):
        np.testing.assert_array_equal(wa, wb)
        assert not np.array_equal(wa, wc)
    np.testing.assert_array_equal(a.curves.val_rmse, b.curves.val_rmse)


def test_early_stopping_stops(data) -> None:
    x, _, y = data
    spec = BNNSpec(3, (8,), 2, noise_var=(NOISE**2, (10 * NOISE) ** 2))
    cfg = dataclasses.replace(FAST, max_epochs=500, patience=3, min_delta=0.05)
    tb = train_bnn_group(x[:800], y[:800], spec, cfg, seed=0)
    assert tb.info["epochs_run"] < 500


def test_learned_noise(data) -> None:
    x, _, y = data
    spec = BNNSpec(3, (16,), 2, noise_var=(4 * NOISE**2, 4 * (10 * NOISE) ** 2), learn_noise=True)
    cfg = dataclasses.replace(FAST, lr_final=FAST.lr, patience=10**6)  # noise converges slowly
    tb = train_bnn_group(x[:2400], y[:2400], spec, cfg, seed=0)
    est = np.sqrt(tb.noise_var)  # initialised at twice the true std
    np.testing.assert_allclose(est, [NOISE, 10 * NOISE], rtol=0.25)


def test_rich_progress_runs(data) -> None:
    x, _, y = data
    spec = BNNSpec(3, (4,), 2, noise_var=1.0, output_names=("px", "py"))
    cfg = dataclasses.replace(FAST, max_epochs=2, progress=True)
    tb = train_bnn_group(x[:300], y[:300], spec, cfg, seed=0, name="kinematic")
    assert tb.info["epochs_run"] == 2


# ------------------------------------------------------------------ bad input
def test_nan_names_column_and_rows() -> None:
    x = np.zeros((50, 3))
    x[[4, 9, 30], 1] = np.nan
    x[7, 2] = np.inf
    spec = BNNSpec(3, (4,), 1, noise_var=1.0, input_names=("m1", "m2", "m3"))
    with pytest.raises(ValueError, match=r"X column 1 \('m2'\) has NaN .* rows 4, 9, 30"):
        train_bnn_group(x, np.zeros((50, 1)), spec, FAST)
    y = np.zeros((50, 1))
    y[12, 0] = -np.inf
    with pytest.raises(ValueError, match=r"Y column 0 has inf values in 1 row\(s\): rows 12"):
        train_bnn_group(np.zeros((50, 3)), y, spec, FAST)


def test_check_finite_many_rows() -> None:
    a = np.ones((100, 2))
    a[10:30, 0] = np.nan
    with pytest.raises(ValueError, match=r"in 20 row\(s\): rows 10, 11, 12, 13, 14 \(\+15 more\)"):
        check_finite(a, "dataset")


def test_too_few_samples() -> None:
    spec = BNNSpec(2, (4,), 1, noise_var=1.0)
    with pytest.raises(ValueError, match="too few samples for the validation split: 12 given"):
        train_bnn_group(np.zeros((12, 2)), np.zeros((12, 1)), spec, FAST)


def test_shape_mismatch() -> None:
    spec = BNNSpec(2, (4,), 2, noise_var=1.0)
    with pytest.raises(ValueError, match="X has 3 columns, spec expects n_inputs=2"):
        train_bnn_group(np.zeros((100, 3)), np.zeros((100, 2)), spec, FAST)
    with pytest.raises(ValueError, match="Y has 1 columns, spec expects n_networks=2"):
        train_bnn_group(np.zeros((100, 2)), np.zeros((100, 1)), spec, FAST)
    with pytest.raises(ValueError, match="X has 100 rows but Y has 99"):
        train_bnn_group(np.zeros((100, 2)), np.zeros((99, 2)), spec, FAST)


def test_bad_spec() -> None:
    with pytest.raises(ValueError, match="noise_var is required"):
        BNNSpec(2, (4,), 2)
    with pytest.raises(ValueError, match="noise_var has 3 entries, expected 1 or 2"):
        BNNSpec(2, (4,), 2, noise_var=(1.0, 1.0, 1.0))
    with pytest.raises(ValueError, match="activation 'relu' unsupported"):
        BNNSpec(2, (4,), 2, noise_var=1.0, activation="relu")
