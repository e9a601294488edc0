"""Predictive distribution: analytic g^T A^-1 g vs jacrev, linearised vs Monte Carlo, growth."""

from __future__ import annotations

import numpy as np
import pytest

from himpc_cli.bnn import BNNSpec, TrainConfig, train_bnn_group
from himpc_cli.bnn.predictive import epistemic_variance_jacrev
from himpc_cli.bnn.synthetic import smooth_regression

NOISE = 0.05
N_MC = 4000


@pytest.fixture(scope="module", params=[(16,), (12, 8)], ids=["1x16", "12-8"])
def trained(request: pytest.FixtureRequest):
    rng = np.random.default_rng(1)
    x, _, y = smooth_regression(1500, 3, 2, NOISE, rng)
    spec = BNNSpec(3, request.param, 2, noise_var=NOISE**2)
    cfg = TrainConfig(max_epochs=120, batch_size=128, patience=20, progress=False)
    return train_bnn_group(x, y, spec, cfg, seed=0)


def test_analytic_quadratic_form_equals_jacrev(trained) -> None:
    x = np.random.default_rng(2).uniform(-4, 4, size=(25, 3))
    ref = epistemic_variance_jacrev(trained, x)
    np.testing.assert_allclose(trained.predict(x).epistemic_var, ref, rtol=1e-10, atol=0)


def test_linearised_matches_monte_carlo_in_training_region(trained) -> None:
    """Tolerances: the MC variance estimate has relative std sqrt(2/(S-1)) = 2.2 % for
    S = 4000, so over 100 points the max deviation is ~3.5 sigma ~ 8 %; we allow 12 % max
    and 5 % median on the epistemic part (linearisation error is small where the posterior
    is tight). The total variance must agree to 3 % (it is dominated by beta^-1 here, so
    this mostly checks the noise bookkeeping); the MC mean must lie within 0.15 epistemic
    std of y(x, w*) (MC error 0.016 std + linearisation bias)."""
    x = np.random.default_rng(3).uniform(-0.9, 0.9, size=(100, 3))
    lin = trained.predict(x)
    mc = trained.predict_mc(x, n_samples=N_MC, seed=5)
    rel = np.abs(mc.epistemic_var / lin.epistemic_var - 1.0)
    assert np.median(rel) < 0.05, np.median(rel)
    assert rel.max() < 0.12, rel.max()
    assert np.abs(mc.var / lin.var - 1.0).max() < 0.03
    assert (np.abs(mc.mean - lin.mean) / np.sqrt(lin.epistemic_var)).max() < 0.15


def test_mc_is_seeded(trained) -> None:
    x = np.zeros((3, 3))
    a = trained.predict_mc(x, n_samples=50, seed=1)
    b = trained.predict_mc(x, n_samples=50, seed=1)
    np.testing.assert_array_equal(a.var, b.var)


def test_epistemic_variance_grows_away_from_data(trained) -> None:
    rng = np.random.default_rng(4)
    med = []
    for scale in (1.0, 3.0, 5.0):  # training data is uniform in [-1, 1]^3
        x = rng.uniform(-scale, scale, size=(400, 3))
        med.append(np.median(trained.predict(x).epistemic_var, axis=0))
    med = np.array(med)
    assert np.all(med[1] > 3.0 * med[0]), med
    assert np.all(med[2] > 10.0 * med[0]), med
    # outside the data box (|x|_inf in [3, 5]) vs inside
    x_out = rng.uniform(3.0, 5.0, size=(200, 3)) * rng.choice([-1.0, 1.0], size=(200, 3))
    x_in = rng.uniform(-1.0, 1.0, size=(200, 3))
    out = trained.predict(x_out).epistemic_var.min(axis=0)
    inside = np.median(trained.predict(x_in).epistemic_var, axis=0)
    assert np.all(out > inside), (out, inside)


def test_predict_rejects_bad_input(trained) -> None:
    with pytest.raises(ValueError, match="X has 2 columns, model expects 3 inputs"):
        trained.predict(np.zeros((4, 2)))
    bad = np.zeros((4, 3))
    bad[2, 0] = np.nan
    with pytest.raises(ValueError, match="X column 0 has NaN values in 1 row"):
        trained.predict(bad)
