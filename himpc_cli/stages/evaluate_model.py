"""The ``evaluate-model`` stage: Table I (paper IV-A-1) and the model's calibration.

Writes an evaluation artifact under ``<paths.root>/evaluations/<id>/`` with Table I(a)
(kinematic RMSE per axis, mm) and I(b) (torque RMSE per motor, N·m) for the train and test
splits as CSV, Markdown and LaTeX; the same tables against the noiseless truth and for the
uncorrected approximate model; the test-set NLL and ±1/2/3σ coverage; a calibration plot
and a predicted-vs-measured plot; and ``metrics.json`` with every number.
"""

from __future__ import annotations

import json
from typing import Any

import numpy as np
import pandas as pd
from omegaconf import DictConfig
from rich.console import Console

from himpc_cli.errors import UserError
from himpc_cli.evaluation.metrics import (
    CALIBRATION_LEVELS,
    GroupPrediction,
    coverage,
    gaussian_nll,
    predict_group,
    rmse,
    sigma_coverage,
)
from himpc_cli.models.artifact import LearnedGroup, LearnedModel, load_model
from himpc_cli.models.columns import check_columns_present, finite_rows
from himpc_cli.report.figures_model import calibration_png, predicted_vs_measured_png
from himpc_cli.report.paper_reference import TABLE_I
from himpc_cli.report.tables import Table
from himpc_cli.store import ArtifactStore, content_id

KIND = "evaluations"
MOTOR_LABELS = {"roll": "Roll", "elbow1": "Elbow 1", "elbow2": "Elbow 2", "pitch": "Pitch",
                "yaw": "Yaw"}
"""Paper column names of the Micro-IGES motors."""


def output_labels(name: str, group: LearnedGroup, manifest: dict[str, Any]) -> list[str]:
    """Table headers of a group's outputs: x, y, z for positions; motor names for torques."""
    targets = group.columns.targets
    if name == "kinematic" and all(t.startswith("p_") for t in targets):
        return [t[2:] for t in targets]
    motors = manifest.get("robot", {}).get("motor_names", [])
    if len(motors) == len(targets):
        return [MOTOR_LABELS.get(m, m) for m in motors]
    return targets


def _unit(name: str) -> tuple[float, str]:
    return (1e3, "mm") if name == "kinematic" else (1.0, "N·m")


def _splits(frame: pd.DataFrame) -> dict[str, pd.DataFrame]:
    if "split" not in frame.columns:
        return {"All data": frame}
    return {"Train set": frame[frame["split"] == "train"],
            "Test set": frame[frame["split"] == "test"]}


def evaluate_group(name: str, group: LearnedGroup, frame: pd.DataFrame,
                   labels: list[str]) -> tuple[dict[str, Table], dict[str, Any], GroupPrediction]:
    """Tables (by file stem) and metrics of one group on the dataset's splits."""
    scale, unit = _unit(name)
    used = group.columns.inputs + group.columns.targets + group.columns.baseline
    frame = frame[finite_rows(frame, used, f"{name} model", drop=True)]
    letter = "a" if name == "kinematic" else "b"
    what = "kinematic model" if name == "kinematic" else "dynamic model"
    main = Table(f"Table I({letter}): RMSE ({unit}) of the BNN {what} vs the measurements",
                 ["", *labels], note=f"RMSE in {unit}; measurements include the injected "
                                     "noise (the paper's comparison).")
    vs_truth = Table(f"RMSE ({unit}) of the BNN {what} vs the noiseless truth",
                     ["", *labels])
    approx = Table(f"RMSE ({unit}) of the uncorrected approximate model vs the measurements",
                   ["", *labels])
    metrics: dict[str, Any] = {"labels": labels, "unit": unit}
    test_pred: GroupPrediction | None = None
    for split, rows in _splits(frame).items():
        pred = predict_group(group, rows)
        key = split.split()[0].lower()
        err = rmse(pred.mean, pred.measured) * scale
        main.rows.append([split, *err.tolist()])
        metrics[f"rmse_{key}"] = err.tolist()
        if pred.truth is not None:
            err_true = rmse(pred.mean, pred.truth) * scale
            vs_truth.rows.append([split, *err_true.tolist()])
            metrics[f"rmse_vs_truth_{key}"] = err_true.tolist()
        if pred.baseline is not None:
            err_app = rmse(pred.baseline, pred.measured) * scale
            approx.rows.append([split, *err_app.tolist()])
            metrics[f"rmse_approx_{key}"] = err_app.tolist()
        if key in ("test", "all"):
            test_pred = pred
    assert test_pred is not None
    paper = TABLE_I.get(name, {})
    if paper and all(label in paper["Test set"] for label in labels):
        main.note += (" Rows '(paper)': the published values of the authors' V-REP "
                      "simulation, for comparison of trends, not identical numbers.")
        for split, values in paper.items():
            main.rows.append([f"{split} (paper)", *[values[label] for label in labels]])
    noise_std = np.sqrt(group.bnn.noise_var) * scale
    metrics["noise_std"] = noise_std.tolist()
    metrics["rmse_test_over_noise"] = (np.asarray(metrics.get("rmse_test",
                                                  metrics.get("rmse_all"))) / noise_std).tolist()
    metrics["nll_test"] = gaussian_nll(test_pred).tolist()
    metrics["coverage_test"] = sigma_coverage(test_pred)
    metrics["calibration_levels"] = CALIBRATION_LEVELS.tolist()
    metrics["calibration_observed"] = coverage(test_pred, CALIBRATION_LEVELS).tolist()
    calib = Table(f"Calibration of the {what} on the test set", ["", *labels])
    calib.rows.append(["mean NLL [nats]", *metrics["nll_test"]])
    for k in (1, 2, 3):
        nominal = metrics["coverage_test"][f"{k}sigma_nominal"][0]
        calib.rows.append([f"±{k}σ coverage (nominal {nominal:.3f})",
                           *metrics["coverage_test"][f"{k}sigma"]])
    tables = {"table_I": main, "approx_model_rmse": approx, "rmse_vs_truth": vs_truth,
              "calibration": calib}
    return {stem: t for stem, t in tables.items() if t.rows}, metrics, test_pred


def run_evaluate_model(cfg: DictConfig, store: ArtifactStore | None = None) -> str:
    """Evaluate ``cfg.model`` on its dataset (or ``cfg.dataset``); returns the evaluation id."""
    store = store or ArtifactStore(cfg.paths.root)
    model: LearnedModel = load_model(store, str(cfg.model))
    dataset_ref = str(cfg.dataset) if cfg.dataset else model.dataset_id
    frame, data_manifest = store.load_dataset(dataset_ref)
    data_robot = data_manifest.get("robot", {}).get("name", "unknown")
    if data_robot != model.robot_name:
        raise UserError(f"dataset {data_manifest['id']} is of robot '{data_robot}' but model "
                        f"{model.model_id} was trained on robot '{model.robot_name}'")
    for name, group in model.groups.items():
        check_columns_present(frame, group.columns, f"model {model.model_id} ({name})")
    eval_id = content_id(KIND, {"model": model.model_id, "dataset": data_manifest["id"]})
    console = Console()
    files: dict[str, bytes] = {}
    metrics: dict[str, Any] = {}
    curves, scatter, printed = {}, {}, []
    for name, group in model.groups.items():
        labels = output_labels(name, group, data_manifest)
        tables, group_metrics, test_pred = evaluate_group(name, group, frame, labels)
        metrics[name] = group_metrics
        for stem, table in tables.items():
            files.update(table.files(f"{stem}_{name}"))
        printed += list(tables.values())
        curves[name] = (CALIBRATION_LEVELS, np.asarray(group_metrics["calibration_observed"]),
                        labels)
        scale, unit = _unit(name)
        scatter[name] = (test_pred, labels, scale, unit)
    files["calibration.png"] = calibration_png(curves)
    files["predicted_vs_measured.png"] = predicted_vs_measured_png(scatter)
    files["metrics.json"] = (json.dumps(metrics, indent=2, sort_keys=True) + "\n").encode()
    manifest = {"lineage": {"model": model.model_id, "dataset": data_manifest["id"]},
                "robot": model.manifest.get("robot", {})}
    folder = store.write_artifact(KIND, eval_id, files, manifest)
    for table in printed:
        console.print(table.to_rich())
    kin = metrics["kinematic"]
    ratio = ", ".join(f"{r:.2f}" for r in kin["rmse_test_over_noise"])
    console.print(f"kinematic test RMSE / noise std: {ratio}")
    console.print(f"evaluation written to {folder}")
    print(eval_id)
    return eval_id
