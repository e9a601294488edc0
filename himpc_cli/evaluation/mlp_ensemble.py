"""The MLP-ensemble baseline of ``evaluate-model``: a deep ensemble of plain networks.

``members`` multi-output MLPs (scikit-learn ``MLPRegressor``, ReLU, Adam, early stopping on
its own ``validation_fraction``), each from its own seed and its own random
``holdout_fraction`` of the model's training rows, on standardised inputs and outputs.
Predictive mean: the members' mean; variance: the variance of the members' means plus the
noise variance, the mean over members of the squared residual on their held-out rows per
output (so its ±kσ coverage compares with the BNN's, whose σ² includes β⁻¹). It runs for
the model groups of ``gp.groups`` (the kinematic group by default), its row is in the
model card.
"""

from __future__ import annotations

import time
import warnings
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from himpc_cli.config.constraints import checked

if TYPE_CHECKING:  # evaluation.metrics imports torch: not with the config schema
    from himpc_cli.evaluation.metrics import GroupPrediction


@dataclass
class MLPEnsembleConfig:
    """MLP-ensemble baseline rows beside the BNN's (``evaluation/mlp_ensemble.py``)."""

    enabled: bool | None = None
    """Fit and report it; null: for data imported with ``import-data`` only."""
    members: int = checked(5, ge=2)
    """Networks in the ensemble [-]."""
    hidden: list[int] = checked(factory=lambda: [64, 64], ge=1)
    """Hidden layer widths of each network [-]."""
    holdout_fraction: float = checked(0.15, gt=0.0, lt=1.0)
    """Training rows each member leaves out to measure its noise variance [-]."""
    max_iter: int = checked(500, ge=1)
    """Largest number of epochs per member (early stopping ends sooner) [-]."""
    seed: int = checked(0, ge=0)
    """Seed of member k: seed + k [-]."""


@dataclass
class MLPResult:
    """Predictions of the ensemble on the evaluation rows and its fit time [s]."""

    prediction: GroupPrediction
    seconds: float


def fit_predict(
    x_train: np.ndarray,
    y_train: np.ndarray,
    x_eval: np.ndarray,
    measured_eval: np.ndarray,
    baseline_eval: np.ndarray | None,
    cfg: MLPEnsembleConfig,
) -> MLPResult:
    """Fit the ensemble on ``x_train`` (N, d), ``y_train`` (N, E) (what the BNN learns:
    targets − baseline) and predict ``x_eval`` (M, d); ``baseline_eval`` (M, E) is added
    back, ``measured_eval`` (M, E) are the measurements."""
    from sklearn.exceptions import ConvergenceWarning
    from sklearn.neural_network import MLPRegressor
    from threadpoolctl import threadpool_limits

    from himpc_cli.evaluation.metrics import GroupPrediction

    start = time.perf_counter()
    xm, xs = x_train.mean(axis=0), x_train.std(axis=0)
    xs = np.where(xs > 0, xs, 1.0)
    ym, ys = y_train.mean(axis=0), y_train.std(axis=0)
    ys = np.where(ys > 0, ys, 1.0)
    xt, xe = (x_train - xm) / xs, (x_eval - xm) / xs
    yt = (y_train - ym) / ys
    n = xt.shape[0]
    means, noise = [], []
    for k in range(cfg.members):
        rng = np.random.default_rng(cfg.seed + k)
        held = rng.random(n) < cfg.holdout_fraction
        net = MLPRegressor(
            hidden_layer_sizes=tuple(cfg.hidden),
            max_iter=cfg.max_iter,
            early_stopping=True,
            random_state=cfg.seed + k,
        )
        # small matrices: one BLAS thread is faster than several competing ones
        with warnings.catch_warnings(), threadpool_limits(1):
            warnings.simplefilter("ignore", ConvergenceWarning)
            net.fit(xt[~held], yt[~held])
        resid = net.predict(xt[held]).reshape(-1, yt.shape[1]) - yt[held]
        noise.append(np.mean(resid**2, axis=0))
        means.append(net.predict(xe).reshape(-1, yt.shape[1]))
    stack = np.asarray(means)  # (K, M, E)
    mean = ym + ys * stack.mean(axis=0)
    var = ys**2 * (stack.var(axis=0, ddof=1) + np.mean(noise, axis=0))
    if baseline_eval is not None:
        mean = mean + baseline_eval
    pred = GroupPrediction(
        measured=measured_eval, mean=mean, var=var, baseline=baseline_eval, truth=None
    )
    return MLPResult(pred, time.perf_counter() - start)
