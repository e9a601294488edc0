"""The model card of an evaluation: one row per model on the evaluated rows.

Rows: every posterior of the BNN group (after σ calibration, and before it when the
model is calibrated, ``bnn/calibration.py``), then the baselines that were fitted (ARD
GP, MLP ensemble). Columns: RMSE per output (mm or N·m), mean Gaussian NLL per output
(nats, SI units), ±1σ and ±2σ coverage per output, training time [s] and the seed spread
of the validation RMSE (std over the seeds ``train-bnn`` trained, each on its own
validation part; ``–`` when one seed was trained). Cells list the outputs in order,
separated by " / ".
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pandas as pd

from himpc_cli.bnn.calibration import calibration_scale, uncalibrated
from himpc_cli.evaluation.metrics import gaussian_nll, predict_group, rmse, sigma_coverage
from himpc_cli.models.artifact import LearnedGroup
from himpc_cli.report.tables import Table


def _join(values: list[float] | np.ndarray, digits: int) -> str:
    return " / ".join(f"{float(v):.{digits}f}" for v in values)


def _row(
    label: str,
    err: np.ndarray,
    nll: np.ndarray,
    cov: dict[str, list[float]],
    seconds: float | None,
    spread: list[float] | None,
) -> list[str | float | None]:
    return [
        label,
        _join(err, 2),
        _join(nll, 2),
        _join(cov["1sigma"], 2),
        _join(cov["2sigma"], 2),
        None if seconds is None else f"{seconds:.1f}",
        None if spread is None else _join(spread, 2),
    ]


def _entry(err: np.ndarray, nll: np.ndarray, cov: dict, seconds: float | None) -> dict:
    return {
        "rmse": np.asarray(err).tolist(),
        "nll": np.asarray(nll).tolist(),
        "coverage": {k: cov[k] for k in ("1sigma", "2sigma", "3sigma") if k in cov},
        "seconds": seconds,
    }


def model_card(
    name: str,
    group: LearnedGroup,
    rows: pd.DataFrame,
    labels: list[str],
    model_manifest: dict[str, Any],
    rows_label: str,
    baselines: dict[str, dict[str, Any]],
) -> tuple[Table, dict[str, Any]]:
    """The card of group ``name`` on ``rows`` (finite rows of its columns) and its
    metrics. ``baselines``: label → metrics with ``rmse`` (display units), ``nll``,
    ``coverage`` (``1sigma``, ``2sigma``) and ``seconds`` (fit time) of a fitted baseline."""
    scale, unit = (1e3, "mm") if name == "kinematic" else (1.0, "N·m")
    seconds = (model_manifest.get("training_seconds") or {}).get(name)
    lap = (model_manifest.get("laplace_seconds") or {}).get(name)
    if seconds is not None and lap is not None:
        seconds += lap
    own = ((model_manifest.get("own_data") or {}).get("groups") or {}).get(name)
    spread = None
    if own is not None and len(own.get("seeds", [])) > 1:
        spread = (np.asarray(own["val_rmse_std"]) * scale).tolist()
    axes = " / ".join(labels)
    table = Table(
        f"Model card: {name} model on the {rows_label.lower()}",
        [
            "model",
            f"RMSE [{unit}] {axes}",
            "mean NLL [nats]",
            "±1σ coverage",
            "±2σ coverage",
            "training [s]",
            f"seed spread of RMSE [{unit}]",
        ],
        note=(
            "Nominal coverage ±1σ 0.683, ±2σ 0.954. Seed spread: std of the validation RMSE "
            "over the seeds train-bnn trained (each on its own validation part)."
        ),
    )
    metrics: dict[str, Any] = {"rows": int(len(rows)), "models": {}}
    variants = [(group, "")]
    if calibration_scale(group.bnn) is not None:
        variants.append(
            (LearnedGroup(uncalibrated(group.bnn), group.columns), ", before σ calibration")
        )
    for member, suffix in variants:
        for posterior in member.bnn.posteriors:
            pred = predict_group(member, rows, posterior)
            err = rmse(pred.mean, pred.measured) * scale
            nll, cov = gaussian_nll(pred), sigma_coverage(pred)
            label = f"BNN {posterior}{suffix}"
            table.rows.append(_row(label, err, nll, cov, seconds, spread))
            metrics["models"][label] = _entry(err, nll, cov, seconds)
    for label, m in baselines.items():
        table.rows.append(
            _row(label, np.asarray(m["rmse"]), m["nll"], m["coverage"], m.get("seconds"), None)
        )
        metrics["models"][label] = _entry(
            np.asarray(m["rmse"]), np.asarray(m["nll"]), m["coverage"], m.get("seconds")
        )
    metrics["seed_spread_rmse"] = spread
    return table, metrics
