"""Held-out-curve test (issue 8 §2.1): is the kinematic model calibrated on a collection
circle it never saw?

Table I's test split is point-wise: its points sit between training points of the same
circles. Here the kinematic group is retrained (the model's own spec, training config and
seed) on the train-split rows of the other circles and tested on every row of the held-out
one; a model with a Laplace posterior gets it refitted on the same rows.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any

import numpy as np
import pandas as pd

from himpc_cli.bnn import make_progress, train_bnn_group
from himpc_cli.bnn.stage_config import LaplaceSettings
from himpc_cli.errors import UserError
from himpc_cli.evaluation.config import HeldoutConfig
from himpc_cli.evaluation.metrics import (
    CALIBRATION_LEVELS,
    coverage,
    gaussian_nll,
    predict_group,
    rmse,
    sigma_coverage,
)
from himpc_cli.evaluation.posteriors import posterior_names, refit_posteriors
from himpc_cli.models.artifact import LearnedGroup
from himpc_cli.models.columns import group_arrays
from himpc_cli.report.tables import Table

COLUMN = "trajectory"


@dataclass
class HeldoutResult:
    """Metrics (JSON-able), the table and the calibration curves per posterior."""

    metrics: dict[str, Any]
    table: Table
    curves: dict[str, np.ndarray]
    """Posterior -> observed coverage (L, E) at ``CALIBRATION_LEVELS``."""


def check_heldout(cfg: HeldoutConfig, frame: pd.DataFrame, dataset_id: str) -> int | None:
    """The held-out circle, or None if disabled; UserError if the dataset lacks it."""
    if cfg.trajectory is None:
        return None
    if COLUMN not in frame.columns:
        raise UserError(
            f"heldout.trajectory={cfg.trajectory}: dataset {dataset_id} has no "
            f"'{COLUMN}' column (set heldout.trajectory=null)"
        )
    circles = sorted(int(c) for c in pd.unique(frame[COLUMN]))
    if int(cfg.trajectory) not in circles:
        raise UserError(
            f"heldout.trajectory={cfg.trajectory}: dataset {dataset_id} has no "
            f"such curve (its trajectories: {', '.join(map(str, circles))})"
        )
    if len(circles) < 2:
        raise UserError(
            f"heldout.trajectory={cfg.trajectory}: dataset {dataset_id} has only "
            "one curve, nothing to train on"
        )
    return int(cfg.trajectory)


def run_heldout(
    group: LearnedGroup, frame: pd.DataFrame, held: int, labels: list[str], laplace: LaplaceSettings
) -> HeldoutResult:
    """Retrain ``group`` without circle ``held`` and evaluate every posterior on it.

    ``frame`` holds only finite rows of the group's columns; rows of the ``train`` split
    (all rows without a ``split`` column) of the other circles are trained on; ``laplace``
    the settings of the Laplace refit (used if the group has a Laplace posterior)."""
    start = time.perf_counter()
    traj = frame[COLUMN].to_numpy()
    in_train = (frame["split"] == "train").to_numpy() if "split" in frame.columns else True
    train_rows = frame[(traj != held) & in_train]
    test_rows = frame[traj == held]
    x, y = group_arrays(train_rows, group.columns)
    source = group.bnn
    try:
        with make_progress() as progress:
            retrained = train_bnn_group(
                x,
                y,
                source.spec,
                source.train_cfg,
                seed=source.seed,
                progress=progress,
                name=f"kinematic without {held}",
            )
        retrained = refit_posteriors(source, retrained, x, y, laplace)
    except ValueError as exc:
        raise UserError(f"heldout.trajectory={held}: retraining failed: {exc}") from None
    train_seconds = time.perf_counter() - start
    refit = LearnedGroup(retrained, group.columns)
    others = sorted(int(c) for c in pd.unique(train_rows[COLUMN]))
    table = Table(
        f"Held-out curve: kinematic model retrained on trajectories {others}, "
        f"tested on trajectory {held}",
        ["", *labels],
        note=f"{len(train_rows)} training rows, {len(test_rows)} test rows; RMSE "
        "in mm vs the measurements; NLL in nats (SI units).",
    )
    metrics: dict[str, Any] = {
        "trajectory": held,
        "train_trajectories": others,
        "n_train": len(train_rows),
        "n_test": len(test_rows),
        "posteriors": {},
    }
    curves: dict[str, np.ndarray] = {}
    for name in posterior_names(retrained):
        pred = predict_group(refit, test_rows, name)
        err = rmse(pred.mean, pred.measured) * 1e3
        entry: dict[str, Any] = {
            "rmse_mm": err.tolist(),
            "nll": gaussian_nll(pred).tolist(),
            "coverage": sigma_coverage(pred),
            "calibration_observed": coverage(pred, CALIBRATION_LEVELS).tolist(),
        }
        if pred.truth is not None:
            entry["rmse_vs_truth_mm"] = (rmse(pred.mean, pred.truth) * 1e3).tolist()
        if pred.baseline is not None:
            entry["rmse_approx_mm"] = (rmse(pred.baseline, pred.measured) * 1e3).tolist()
        entry["sigma_median_mm"] = (np.median(np.sqrt(pred.var), axis=0) * 1e3).tolist()
        metrics["posteriors"][name] = entry
        curves[name] = np.asarray(entry["calibration_observed"])
        table.rows.append([f"RMSE [mm] ({name})", *err.tolist()])
        table.rows.append([f"median σ [mm] ({name})", *entry["sigma_median_mm"]])
        table.rows.append([f"mean NLL ({name})", *entry["nll"]])
        for k in (1, 2, 3):
            nominal = entry["coverage"][f"{k}sigma_nominal"][0]
            table.rows.append(
                [f"±{k}σ coverage, nominal {nominal:.3f} ({name})", *entry["coverage"][f"{k}sigma"]]
            )
    if "rmse_approx_mm" in metrics["posteriors"].get("meanfield", {}):
        table.rows.append(
            [
                "RMSE [mm] of the approximate model",
                *metrics["posteriors"]["meanfield"]["rmse_approx_mm"],
            ]
        )
    metrics["wall_seconds"] = time.perf_counter() - start
    metrics["train_seconds"] = train_seconds
    return HeldoutResult(metrics, table, curves)
