"""Own data modelled well by default: the own-data training defaults (gated on imported
data), σ calibration folded into the posteriors (and so into the CasADi export), the
seeds and the model card."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from himpc_cli.bnn import BNNSpec, TrainConfig, fit_laplace, train_bnn_group
from himpc_cli.bnn.calibration import (
    calibrated,
    calibration_scale,
    coverages,
    fit_scale,
    nominal,
    uncalibrated,
)
from himpc_cli.bnn.casadi_export import evaluate_casadi
from himpc_cli.bnn.own_data import train_seeds
from himpc_cli.bnn.own_data_config import OwnDataSettings, applies, with_defaults
from himpc_cli.bnn.stage_config import BNNConfig, LaplaceSettings
from himpc_cli.bnn.train import validation_indices

QUICK = TrainConfig(max_epochs=150, lr_decay_epochs=150, patience=30, progress=False)


def heteroscedastic(n: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """y = sin(2x) + ε with std 0.05 + 0.25 x² on x ∈ [-1.5, 1.5]: (N, 1), (N, 1)."""
    rng = np.random.default_rng(seed)
    x = rng.uniform(-1.5, 1.5, (n, 1))
    y = np.sin(2 * x) + rng.normal(0.0, 1.0, (n, 1)) * (0.05 + 0.25 * x**2)
    return x, y


def small_bnn(x: np.ndarray, y: np.ndarray, learn: bool = True, hidden=(16,)):
    spec = BNNSpec(n_inputs=x.shape[1], hidden=hidden, n_networks=y.shape[1], learn_noise=learn)
    return train_bnn_group(x, y, spec, QUICK, seed=0)


def test_scale_hits_the_nominal_share() -> None:
    rng = np.random.default_rng(1)
    resid = rng.normal(0.0, [1.0, 3.0], (4000, 2))
    s = fit_scale(resid, np.ones_like(resid))
    np.testing.assert_allclose(s, [1.0, 3.0], rtol=0.05)
    cov = coverages(resid, np.ones_like(resid) * s**2)["2sigma"]
    np.testing.assert_allclose(cov, nominal(2.0), atol=1e-3)
    with pytest.raises(ValueError, match="finite"):
        fit_scale(resid, np.zeros_like(resid))


@pytest.mark.slow
def test_calibration_brings_2sigma_into_range_on_heteroscedastic_data() -> None:
    x, y = heteroscedastic(1500, 0)
    bnn = small_bnn(x, y)
    x_val, y_val = heteroscedastic(1500, 1)
    x_test, y_test = heteroscedastic(3000, 2)
    # a homoscedastic β⁻¹ learned on the noisiest rows' neighbours mis-states σ at the edges;
    # scale it on validation rows, check on unseen test rows
    before = bnn.predict(x_val)
    s = fit_scale(y_val - before.mean, before.var)
    cal = calibrated(bnn, s, {"rows": 1500})
    test = cal.predict(x_test)
    cov2 = coverages(y_test - test.mean, test.var)["2sigma"][0]
    assert 0.93 <= cov2 <= 0.97
    # a badly stated noise: calibration repairs it
    wrong = dataclasses.replace(bnn, noise_var=bnn.noise_var * 0.05)
    pred = wrong.predict(x_val)
    far = coverages(y_test - wrong.predict(x_test).mean, wrong.predict(x_test).var)["2sigma"][0]
    fixed = calibrated(wrong, fit_scale(y_val - pred.mean, pred.var), {})
    t = fixed.predict(x_test)
    assert far < 0.9 and 0.93 <= coverages(y_test - t.mean, t.var)["2sigma"][0] <= 0.97


def test_calibration_is_folded_into_every_posterior_and_the_casadi_export() -> None:
    x, y = heteroscedastic(300, 3)
    y2 = np.column_stack([y, 2 * y + 0.1])
    spec = BNNSpec(n_inputs=1, hidden=(6,), n_networks=2, noise_var=(0.01, 0.04))
    cfg = TrainConfig(max_epochs=20, lr_decay_epochs=20, progress=False)
    bnn = fit_laplace(train_bnn_group(x, y2, spec, cfg, seed=0), x, y2, LaplaceSettings())
    s = np.array([1.7, 0.6])
    cal = calibrated(bnn, s, {"rows": 1})
    xq = np.linspace(-2.0, 2.0, 9)[:, None]
    for posterior in ("meanfield", "laplace"):
        a, b = bnn.predict(xq, posterior), cal.predict(xq, posterior)
        np.testing.assert_allclose(b.mean, a.mean)
        np.testing.assert_allclose(b.var, a.var * s**2, rtol=1e-9)
        exported = cal.to_casadi(posterior, rank=10_000)
        var = evaluate_casadi(exported.var, xq)
        np.testing.assert_allclose(var, b.var, rtol=1e-8)
    # the truncated Laplace form (the MPC's default) scales too
    np.testing.assert_allclose(
        evaluate_casadi(cal.to_casadi("laplace").var, xq),
        evaluate_casadi(bnn.to_casadi("laplace").var, xq) * s**2,
        rtol=1e-8,
    )
    np.testing.assert_allclose(calibration_scale(cal), s)
    back = uncalibrated(cal)
    assert calibration_scale(back) is None
    np.testing.assert_allclose(back.predict(xq, "laplace").var, bnn.predict(xq, "laplace").var)
    # stored and loaded with the model
    from himpc_cli.bnn import TrainedBNN

    loaded = TrainedBNN.from_state(*cal.to_state())
    np.testing.assert_allclose(calibration_scale(loaded), s)
    with pytest.raises(ValueError, match="calibrated already"):
        calibrated(cal, s, {})


def test_defaults_apply_to_imported_data_only_and_keep_given_values() -> None:
    settings = OwnDataSettings()
    assert applies(settings, imported=True) and not applies(settings, imported=False)
    assert applies(dataclasses.replace(settings, mode="on"), imported=False)
    assert not applies(dataclasses.replace(settings, mode="off"), imported=True)
    cfg, plan = with_defaults(BNNConfig(), settings, n_patterns=4)
    assert cfg.kinematic.hidden_candidates == settings.hidden_candidates
    assert [1 * 20] in cfg.kinematic.hidden_candidates and [128, 128, 128] in (
        cfg.kinematic.hidden_candidates
    )
    assert cfg.train.max_epochs == settings.max_epochs
    assert cfg.train.val_split == "by_trajectory" and cfg.train.refit
    assert set(plan.applied) >= {"bnn.train.val_split", "bnn.kinematic.hidden_candidates"}
    given = dataclasses.replace(
        BNNConfig(),
        train=dataclasses.replace(BNNConfig().train, max_epochs=77, val_split="random"),
    )
    given = dataclasses.replace(
        given, kinematic=dataclasses.replace(given.kinematic, hidden_candidates=[[5]])
    )
    cfg, plan = with_defaults(given, settings, n_patterns=4)
    assert cfg.train.max_epochs == 77 and cfg.kinematic.hidden_candidates == [[5]]
    # "random" is the schema default, so it is replaced: a given value equal to the
    # default is not told apart (own_data.mode=off keeps every paper setting)
    assert cfg.train.val_split == "by_trajectory"
    cfg, _ = with_defaults(BNNConfig(), settings, n_patterns=2)  # too few patterns
    assert cfg.train.val_split == "random" and not cfg.train.refit


def test_paper_model_identity_has_no_own_data() -> None:
    from omegaconf import OmegaConf

    from himpc_cli.hydra_bridge import compose_config, split_hydra
    from himpc_cli.stages.train_bnn import model_identity

    job, _ = split_hydra(compose_config("train_bnn", []))
    identity = model_identity(job, "ds-x")
    assert set(identity) == {"bnn", "dataset", "seed", "drop_nonfinite"}
    assert identity["bnn"] == OmegaConf.to_container(job.bnn, resolve=True)
    assert "own_data" in model_identity(job, "ds-x", OwnDataSettings())


def _patterns(n_per: int, seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Four motion patterns of a 2-input function with fine structure: x (N, 2), y (N, 1)."""
    rng = np.random.default_rng(seed)
    xs, labels = [], []
    for k in range(4):
        t = np.linspace(0, 1, n_per)
        phase = rng.uniform(0, 2 * np.pi, 2)
        xs.append(
            np.column_stack(
                [
                    np.sin(2 * np.pi * (k + 2) * t + phase[0]),
                    np.cos(2 * np.pi * (k + 3) * t + phase[1]),
                ]
            )
        )
        labels.append(np.full(n_per, k))
    x = np.concatenate(xs)
    y = (np.sin(4 * x[:, 0]) * np.cos(3 * x[:, 1]) + 0.5 * np.sin(6 * x[:, 1]))[:, None]
    return x, y + rng.normal(0, 0.02, y.shape), np.concatenate(labels)


@pytest.mark.slow
def test_default_selection_picks_a_larger_network_when_the_data_need_one() -> None:
    x, y, groups = _patterns(400, 0)
    spec = BNNSpec(n_inputs=2, hidden=(20,), n_networks=1, learn_noise=True)
    cfg = TrainConfig(max_epochs=400, lr_decay_epochs=300, patience=40, progress=False)
    settings = dataclasses.replace(OwnDataSettings(), seeds=2)

    def train(s: BNNSpec, seed: int, g):
        return train_bnn_group(x, y, s, cfg, seed=seed, groups=g)

    kept, record, tried = train_seeds(
        x,
        y,
        spec,
        [tuple(h) for h in settings.hidden_candidates],
        cfg,
        0,
        "val_nll",
        train,
        groups,
        True,
        settings,
        lambda b: b,
    )
    assert tried is not None and len(tried) == len(settings.hidden_candidates)
    assert record["hidden"] != [20] and kept.spec.n_params > spec.n_params
    assert [p["seed"] for p in record["seeds"]] == [0, 1]
    # each seed holds out its own patterns, the calibration pools them
    for p, s in zip(record["seeds"], (0, 1), strict=True):
        val = validation_indices(x.shape[0], cfg, s, groups)
        assert p["held_out"] == sorted(np.unique(groups[val]).tolist())
    cal = record["calibration"]
    assert cal["rows"] == sum(p["val_rows"] for p in record["seeds"])
    np.testing.assert_allclose(cal["coverage_after"]["2sigma"], nominal(2.0), atol=0.01)
    np.testing.assert_allclose(calibration_scale(kept), cal["scale"])


def test_sparse_gp_equals_the_exact_one_with_every_row_inducing() -> None:
    from sklearn.gaussian_process import GaussianProcessRegressor
    from sklearn.gaussian_process.kernels import RBF, ConstantKernel, WhiteKernel

    from himpc_cli.evaluation.config import GPBaselineConfig
    from himpc_cli.evaluation.gp_baseline import dtc_predict, fit_predict

    x, y = heteroscedastic(120, 5)
    xe = np.linspace(-2.0, 2.0, 7)[:, None]
    kernel = ConstantKernel(0.8) * RBF([0.7]) + WhiteKernel(0.05)
    gp = GaussianProcessRegressor(kernel, optimizer=None).fit(x, y[:, 0])
    mu, sd = gp.predict(xe, return_std=True)
    mean, var = dtc_predict(kernel, x, x, y[:, 0], xe)
    np.testing.assert_allclose(mean, mu, atol=1e-4)  # jitter 1e-8 on K_ZZ
    np.testing.assert_allclose(var, sd**2, rtol=1e-3, atol=1e-6)
    # beyond max_train_rows: every row conditions the sparse GP, a subset without all_rows
    cfg = GPBaselineConfig(enabled=True, max_train_rows=50, hyper_rows=40, all_rows=True)
    sparse = fit_predict(x, y, xe, np.sin(2 * xe), None, cfg)
    subset = fit_predict(x, y, xe, np.sin(2 * xe), None, dataclasses.replace(cfg, all_rows=False))
    assert sparse.n_train == 120 and subset.n_train == 50
    assert np.all(sparse.prediction.var > 0) and np.all(np.isfinite(sparse.prediction.mean))
