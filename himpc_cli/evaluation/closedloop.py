"""Closed-loop test on stored runs (issue 8 §2.3): is σ_P informative where the controller
actually drove the robot?

For every tracking step of a run the measured motor positions θ and the TRUE (noiseless)
tip are read from the run's ``log.mcap``; each posterior of the evaluated model predicts
P̃(θ) and σ_P(θ), and the true error P̃ − P_true is set against σ_P (the predictive std
including β⁻¹, norms over x, y, z) and the distance of θ from the training postures.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from himpc_cli.comparison.runlog import read_track_series
from himpc_cli.errors import UserError
from himpc_cli.evaluation.metrics import GroupPrediction, sigma_coverage
from himpc_cli.evaluation.posteriors import MEANFIELD, posterior_names
from himpc_cli.evaluation.stats import PostureDistance, spearman
from himpc_cli.evaluation.tip import TipPredictor
from himpc_cli.report.tables import Table
from himpc_cli.store import ArtifactStore
from himpc_cli.store.lineage import check_use

KIND = "runs"


@dataclass
class StoredRun:
    """θ (K, n) [rad] and true tip (K, 3) [m] along a run's tracking steps, with the tip
    the run's own model predicted (K, 3) [m]."""

    run_id: str
    model: str
    label: str
    theta: np.ndarray
    tip: np.ndarray
    logged_pred: np.ndarray


def resolve_runs(store: ArtifactStore, refs: list[str]) -> list[str]:
    """Run ids of ``refs`` (ids, unique prefixes, ``latest``), in order, without repeats;
    UserError naming a missing or ambiguous one."""
    ids: list[str] = []
    for ref in refs:
        try:
            run_id = store.resolve(KIND, str(ref))
        except UserError as exc:
            raise UserError(f"runs: {exc}") from None
        if run_id not in ids:
            ids.append(run_id)
    return ids


def load_stored_run(store: ArtifactStore, run_id: str, robot_name: str, n_motors: int) -> StoredRun:
    """The verified run ``run_id``; UserError if it is of another robot or has no usable
    tracking steps."""
    manifest = store.verify(KIND, run_id)
    check_use(store, KIND, manifest)
    run_robot = str((manifest.get("robot") or {}).get("name", "unknown"))
    if run_robot != robot_name:
        raise UserError(
            f"runs: run {run_id} is of robot '{run_robot}' but the model was "
            f"trained on robot '{robot_name}'"
        )
    if "log.mcap" not in manifest.get("files", {}):
        raise UserError(f"runs: run {run_id} has no log.mcap (not a track run?)")
    series = read_track_series(store.read_file(KIND, run_id, "log.mcap", manifest))
    good = np.all(np.isfinite(series.theta), axis=1) & np.all(np.isfinite(series.tip), axis=1)
    if series.theta.ndim != 2 or series.theta.shape[1] != n_motors or good.sum() < 3:
        raise UserError(
            f"runs: run {run_id} has no usable tracking steps with {n_motors} "
            "motor positions and a true tip"
        )
    path = manifest.get("path") or {}
    label = (
        f"{run_id} ({manifest.get('controller', '?')}, {path.get('shape', '?')}, "
        f"T = {float(path.get('duration', 0.0)):g} s)"
    )
    return StoredRun(
        run_id,
        str((manifest.get("lineage") or {}).get("model", "unknown")),
        label,
        series.theta[good],
        series.tip[good],
        series.pred_tip[good],
    )


@dataclass
class ClosedLoopResult:
    """Metrics, the table, and per posterior and run the points of the figure."""

    metrics: dict[str, Any]
    table: Table
    points: dict[str, dict[str, dict[str, np.ndarray]]]
    """Posterior -> run id -> {error_norm, sigma_norm, distance} (K,)."""


def evaluate_runs(
    runs: list[StoredRun],
    tip: TipPredictor,
    distance: PostureDistance,
    off_data: float,
    model_id: str,
) -> ClosedLoopResult:
    """σ/error, rank correlation, coverage and distance along every run, per posterior."""
    table = Table(
        "Closed loop: σ_P against the true error along stored runs",
        [
            "run",
            "posterior",
            "steps",
            "median distance [data std]",
            "median |error| [mm]",
            "median σ_P [mm]",
            "median σ_P/|error|",
            "Spearman(σ_P, |error|)",
            "±1σ",
            "±2σ",
            "±3σ",
        ],
        note="error = P̃(θ) − P_true at the measured θ of each tracking step; σ_P "
        "= predictive std incl. β⁻¹, norms over x, y, z; ±kσ: coverage per "
        "axis, averaged over x, y, z (per axis in metrics.json).",
    )
    metrics: dict[str, Any] = {}
    points: dict[str, dict[str, dict[str, np.ndarray]]] = {}
    for run in runs:
        dist = distance(run.theta)
        entry: dict[str, Any] = {
            "label": run.label,
            "model": run.model,
            "n_steps": int(len(run.theta)),
            "distance_median": float(np.median(dist)),
            "distance_max": float(np.max(dist)),
            "n_off_data": int(np.sum(dist > off_data)),
            "posteriors": {},
        }
        for name in posterior_names(tip.group.bnn):
            mean, var = tip.predict(run.theta, name)
            err = mean - run.tip
            e_norm = np.maximum(np.linalg.norm(err, axis=1), 1e-15)
            s_norm = np.sqrt(var.sum(axis=1))
            off = dist > off_data
            cov = sigma_coverage(GroupPrediction(run.tip, mean, var, None, None))
            stats = {
                "error_median_mm": float(np.median(e_norm) * 1e3),
                "sigma_median_mm": float(np.median(s_norm) * 1e3),
                "ratio_median": float(np.median(s_norm / e_norm)),
                "ratio_median_off_data": (
                    float(np.median(s_norm[off] / e_norm[off])) if off.any() else None
                ),
                "spearman_sigma_error": spearman(s_norm, e_norm),
                "spearman_sigma_distance": spearman(s_norm, dist),
                "coverage": cov,
            }
            if name == MEANFIELD and run.model == model_id:
                # the run's own model logged P̃ at the same θ: a check of the reading
                stats["max_abs_diff_to_logged_prediction_m"] = float(
                    np.nanmax(np.abs(mean - run.logged_pred))
                )
            entry["posteriors"][name] = stats
            points.setdefault(name, {})[run.run_id] = {
                "error_norm": e_norm,
                "sigma_norm": s_norm,
                "distance": dist,
            }
            rho = stats["spearman_sigma_error"]
            table.rows.append(
                [
                    run.run_id,
                    name,
                    str(entry["n_steps"]),
                    entry["distance_median"],
                    stats["error_median_mm"],
                    stats["sigma_median_mm"],
                    stats["ratio_median"],
                    None if rho is None else rho,
                    *(float(np.mean(cov[f"{k}sigma"])) for k in (1, 2, 3)),
                ]
            )
        metrics[run.run_id] = entry
    return ClosedLoopResult(metrics, table, points)
