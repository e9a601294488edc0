"""The Gaussian-process baseline of ``evaluate-model``: one ARD GP per output of a group,
fitted on the rows the model was trained on, predicting the rows it is evaluated on.

Kernel (scikit-learn): C · RBF(ℓ₁…ℓ_d) + White, on standardised inputs and outputs, one
length scale per input (automatic relevance determination), hyper-parameters by maximum
marginal likelihood. The predictive variance includes the white-noise term, so its ±kσ
coverage compares with the BNN's (whose σ² includes β⁻¹). Exact GPs cost O(n³) per
optimiser step: the hyper-parameters are fitted on a seeded subset of ``hyper_rows``
training rows, the posterior (one Cholesky factorisation) on up to ``max_train_rows``
rows (a seeded subset above it; both sizes recorded). With ``all_rows`` the posterior is
conditioned on every training row: exactly up to ``max_train_rows`` rows, beyond it a
sparse GP (deterministic training conditional, DTC) with a seeded subset of
``max_train_rows`` rows as inducing inputs Z:

    mean(x*) = k*Z A⁻¹ K_Zn y,   A = σ² K_ZZ + K_Zn K_nZ,
    var(x*)  = k** − k*Z K_ZZ⁻¹ kZ* + σ² k*Z A⁻¹ kZ* + σ²

(σ² the white-noise level, k the kernel without it), which equals the exact GP when Z
holds every row.
"""

from __future__ import annotations

import time
import warnings
from dataclasses import dataclass

import numpy as np

from himpc_cli.evaluation.config import GPBaselineConfig
from himpc_cli.evaluation.metrics import GroupPrediction


@dataclass
class GPResult:
    """Predictions of the baselines on the evaluation rows and what was fitted."""

    prediction: GroupPrediction
    n_train: int
    n_hyper: int
    length_scales: list[list[float]]
    noise_std: list[float]
    seconds: float


def fit_predict(
    x_train: np.ndarray,
    y_train: np.ndarray,
    x_eval: np.ndarray,
    measured_eval: np.ndarray,
    baseline_eval: np.ndarray | None,
    cfg: GPBaselineConfig,
) -> GPResult:
    """Fit one GP per column of ``y_train`` (N, E) on ``x_train`` (N, d) and predict
    ``x_eval`` (M, d). ``y_train`` is what the BNN learns (targets − baseline);
    ``baseline_eval`` (M, E) is added back to the prediction, which is compared with the
    measured targets ``measured_eval`` (M, E)."""
    from sklearn.exceptions import ConvergenceWarning
    from sklearn.gaussian_process import GaussianProcessRegressor
    from sklearn.gaussian_process.kernels import RBF, ConstantKernel, WhiteKernel

    start = time.perf_counter()
    rng = np.random.default_rng(cfg.seed)
    sparse = bool(cfg.all_rows) and x_train.shape[0] > cfg.max_train_rows
    inducing = np.arange(x_train.shape[0])
    if x_train.shape[0] > cfg.max_train_rows:
        keep = np.sort(rng.choice(x_train.shape[0], cfg.max_train_rows, replace=False))
        if sparse:
            inducing = keep
        else:
            x_train, y_train = x_train[keep], y_train[keep]
    hyper = np.sort(
        rng.choice(x_train.shape[0], min(cfg.hyper_rows, x_train.shape[0]), replace=False)
    )
    x_mean, x_std = x_train.mean(axis=0), x_train.std(axis=0)
    x_std = np.where(x_std > 0, x_std, 1.0)
    xt, xe = (x_train - x_mean) / x_std, (x_eval - x_mean) / x_std
    mean = np.empty((x_eval.shape[0], y_train.shape[1]))
    var = np.empty_like(mean)
    scales, noise = [], []
    d = x_train.shape[1]
    for e in range(y_train.shape[1]):
        y_mean, y_std = y_train[:, e].mean(), y_train[:, e].std() or 1.0
        kernel = ConstantKernel(1.0, (1e-3, 1e3)) * RBF(np.ones(d), (1e-2, 1e3)) + WhiteKernel(
            1e-2, (1e-6, 1e1)
        )
        target = (y_train[:, e] - y_mean) / y_std
        fitted = GaussianProcessRegressor(
            kernel, n_restarts_optimizer=cfg.restarts, random_state=cfg.seed, normalize_y=False
        )
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", ConvergenceWarning)
            fitted.fit(xt[hyper], target[hyper])
        if sparse:
            mu, v = dtc_predict(fitted.kernel_, xt[inducing], xt, target, xe)
        else:
            gp = GaussianProcessRegressor(fitted.kernel_, optimizer=None, normalize_y=False)
            gp.fit(xt, target)
            mu, sd = gp.predict(xe, return_std=True)
            v = sd**2
        mean[:, e] = y_mean + y_std * mu
        var[:, e] = y_std**2 * v
        params = fitted.kernel_.get_params()
        scales.append(np.atleast_1d(params["k1__k2__length_scale"]).tolist())
        noise.append(float(y_std * np.sqrt(params["k2__noise_level"])))
    if baseline_eval is not None:
        mean = mean + baseline_eval
    pred = GroupPrediction(
        measured=measured_eval, mean=mean, var=var, baseline=baseline_eval, truth=None
    )
    return GPResult(
        pred, int(x_train.shape[0]), int(len(hyper)), scales, noise, time.perf_counter() - start
    )


def dtc_predict(
    kernel: object, z: np.ndarray, x: np.ndarray, y: np.ndarray, x_eval: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Sparse (DTC) GP prediction, see the module docstring: ``kernel`` a fitted
    ``k1 + WhiteKernel`` sum, inducing inputs ``z`` (m, d), rows ``x`` (n, d) with targets
    ``y`` (n,), predictions at ``x_eval`` (M, d): mean (M,) and variance incl. noise (M,)."""
    from scipy.linalg import cho_factor, cho_solve, solve_triangular

    k, noise = kernel.k1, float(kernel.k2.noise_level)  # type: ignore[attr-defined]
    kzz = k(z)
    jitter = 1e-8 * float(np.mean(np.diag(kzz)))
    for _ in range(8):  # K_ZZ of many close inducing rows is near singular
        try:
            lzz = np.linalg.cholesky(kzz + jitter * np.eye(z.shape[0]))
            break
        except np.linalg.LinAlgError:
            jitter *= 10.0
    else:
        raise np.linalg.LinAlgError("sparse GP: K_ZZ is not positive definite")
    # stable form: V = L⁻¹ K_Zn, B = σ² I + V Vᵀ (so A = L B Lᵀ), w = L⁻¹ k_Z*
    v = solve_triangular(lzz, k(z, x), lower=True)
    b = cho_factor(noise * np.eye(z.shape[0]) + v @ v.T, lower=True)
    w = solve_triangular(lzz, k(z, x_eval), lower=True)
    mean = w.T @ cho_solve(b, v @ y)
    q = np.sum(w * w, axis=0)
    s = noise * np.sum(w * cho_solve(b, w), axis=0)
    return mean, np.maximum(k.diag(x_eval) - q + s, 0.0) + noise
