"""Seed-to-seed spread of stored evaluations (e.g. of ``train-bnn -m seed=0,1,2`` models,
each evaluated on the same data): per output the RMSE and ±2σ coverage of every
evaluation, their mean, sample std and range, and the GP baseline's RMSE beside them."""

from __future__ import annotations

import json
from typing import Any

import numpy as np

from himpc_cli.errors import UserError
from himpc_cli.report.tables import Table
from himpc_cli.store import ArtifactStore
from himpc_cli.store.lineage import check_use

ROW_KEYS = {"Test set": "rmse_test", "All data": "rmse_all", "Evaluation set": "rmse_evaluation"}
"""Which RMSE of ``metrics.json`` belongs to the rows an evaluation's calibration uses."""


def _load(store: ArtifactStore, ref: str, group: str) -> dict[str, Any]:
    eval_id = store.resolve("evaluations", ref)
    manifest = store.verify("evaluations", eval_id)
    check_use(store, "evaluations", manifest)
    metrics = json.loads(store.read_file("evaluations", eval_id, "metrics.json", manifest))
    if group not in metrics:
        raise UserError(f"evaluation {eval_id} has no {group} group")
    model_id = manifest["lineage"]["model"]
    seed = store.read_manifest("models", model_id).get("seed")
    m = metrics[group]
    rows = m.get("evaluated_rows", "Test set")
    return {
        "id": eval_id,
        "model": model_id,
        "seed": seed,
        "dataset": manifest["lineage"]["dataset"],
        "rows": rows,
        "labels": m["labels"],
        "unit": m["unit"],
        "rmse": m[ROW_KEYS[rows]],
        "coverage_2sigma": m["coverage_test"]["2sigma"],
        "gp_rmse": (m.get("gp") or {}).get("rmse"),
        "gp_coverage_2sigma": ((m.get("gp") or {}).get("coverage") or {}).get("2sigma"),
    }


def seed_spread(
    store: ArtifactStore, refs: list[str], group: str = "kinematic"
) -> tuple[Table, dict[str, Any]]:
    """The spread table and its numbers over the evaluations ``refs`` (≥ 2, one dataset)."""
    if len(refs) < 2:
        raise UserError("seed spread: give at least 2 evaluations")
    runs = [_load(store, r, group) for r in refs]
    datasets = {r["dataset"] for r in runs}
    if len(datasets) != 1 or len({r["rows"] for r in runs}) != 1:
        raise UserError(
            f"seed spread: the evaluations are on different data "
            f"({', '.join(sorted(datasets))}); evaluate every model on one dataset"
        )
    labels, unit = runs[0]["labels"], runs[0]["unit"]
    rmse = np.asarray([r["rmse"] for r in runs])
    cov = np.asarray([r["coverage_2sigma"] for r in runs])
    table = Table(
        f"Seed-to-seed spread of the {group} model ({runs[0]['rows'].lower()} of "
        f"{runs[0]['dataset']}, {len(runs)} models)",
        ["", *labels],
        note=f"RMSE in {unit}; std is the sample std over the models.",
    )
    for r in runs:
        table.rows.append([f"RMSE seed {r['seed']} ({r['model']})", *r["rmse"]])
    table.rows.append(["RMSE mean", *rmse.mean(axis=0).tolist()])
    table.rows.append(["RMSE std", *rmse.std(axis=0, ddof=1).tolist()])
    table.rows.append(["RMSE range (max − min)", *np.ptp(rmse, axis=0).tolist()])
    table.rows.append(["±2σ coverage mean", *cov.mean(axis=0).tolist()])
    table.rows.append(["±2σ coverage min", *cov.min(axis=0).tolist()])
    if runs[0]["gp_rmse"] is not None:
        table.rows.append(["ARD GP baseline RMSE", *runs[0]["gp_rmse"]])
        table.rows.append(["ARD GP ±2σ coverage", *runs[0]["gp_coverage_2sigma"]])
    summary = {
        "evaluations": runs,
        "labels": labels,
        "unit": unit,
        "rmse_mean": rmse.mean(axis=0).tolist(),
        "rmse_std": rmse.std(axis=0, ddof=1).tolist(),
        "rmse_range": np.ptp(rmse, axis=0).tolist(),
        "coverage_2sigma_mean": cov.mean(axis=0).tolist(),
        "coverage_2sigma_min": cov.min(axis=0).tolist(),
    }
    return table, summary
