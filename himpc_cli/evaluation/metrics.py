"""Predictions of a learned group on a dataset and their accuracy and calibration metrics.

Everything in SI units (m, N·m); tables convert to millimetres where the paper does.
"""

from __future__ import annotations

from dataclasses import dataclass
from statistics import NormalDist

import numpy as np
import pandas as pd

from himpc_cli.evaluation.posteriors import predict_with
from himpc_cli.models.artifact import LearnedGroup
from himpc_cli.models.columns import group_arrays

SIGMA_LEVELS = (1, 2, 3)
CALIBRATION_LEVELS = np.linspace(0.05, 0.99, 24)
"""Nominal central-interval probabilities of the calibration curve."""


def truth_column(target: str) -> str:
    """Name of the noiseless counterpart of a measured column: p_x -> p_true_x."""
    head, _, tail = target.partition("_")
    return f"{head}_true_{tail}"


@dataclass
class GroupPrediction:
    """Predictions of one group on some rows: ``measured`` and ``mean`` are the model's
    outputs in target units (baseline added back), shape (N, E); ``var`` the predictive
    variance (N, E); ``baseline`` the approximate model alone (or None); ``truth`` the
    noiseless targets (or None)."""

    measured: np.ndarray
    mean: np.ndarray
    var: np.ndarray
    baseline: np.ndarray | None
    truth: np.ndarray | None


def predict_group(
    group: LearnedGroup, rows: pd.DataFrame, posterior: str | None = None
) -> GroupPrediction:
    """Run the group on ``rows`` (which hold its columns) with ``posterior`` (None: the
    group's default posterior)."""
    x, _ = group_arrays(rows, group.columns)
    prediction = (
        group.bnn.predict(x) if posterior is None else predict_with(group.bnn, x, posterior)
    )
    measured = rows[group.columns.targets].to_numpy(dtype=float)
    baseline = (
        rows[group.columns.baseline].to_numpy(dtype=float) if group.columns.baseline else None
    )
    truth_cols = [truth_column(c) for c in group.columns.targets]
    truth = (
        rows[truth_cols].to_numpy(dtype=float)
        if all(c in rows.columns for c in truth_cols)
        else None
    )
    offset = baseline if baseline is not None else 0.0
    return GroupPrediction(measured, prediction.mean + offset, prediction.var, baseline, truth)


def rmse(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Per-column root mean square of a − b, shape (E,)."""
    return np.sqrt(np.mean((a - b) ** 2, axis=0))


def gaussian_nll(pred: GroupPrediction) -> np.ndarray:
    """Mean negative log-likelihood of the measurements per output, shape (E,) [nats]."""
    resid = pred.measured - pred.mean
    return np.mean(0.5 * np.log(2 * np.pi * pred.var) + resid**2 / (2 * pred.var), axis=0)


def coverage(pred: GroupPrediction, levels: np.ndarray) -> np.ndarray:
    """Observed fraction of measurements inside the central intervals of probability
    ``levels`` (L,), shape (L, E)."""
    z = np.array([NormalDist().inv_cdf(0.5 + p / 2) for p in levels])
    ratio = np.abs(pred.measured - pred.mean) / np.sqrt(pred.var)
    return np.mean(ratio[None, :, :] <= z[:, None, None], axis=1)


def sigma_coverage(pred: GroupPrediction) -> dict[str, list[float]]:
    """Observed coverage of ±1σ, ±2σ, ±3σ per output with the nominal values."""
    out: dict[str, list[float]] = {}
    for k in SIGMA_LEVELS:
        ratio = np.abs(pred.measured - pred.mean) / np.sqrt(pred.var)
        out[f"{k}sigma"] = np.mean(ratio <= k, axis=0).tolist()
        out[f"{k}sigma_nominal"] = [2 * NormalDist().cdf(k) - 1] * pred.mean.shape[1]
    return out
