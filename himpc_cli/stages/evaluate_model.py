"""The ``evaluate-model`` stage: Table I (paper IV-A-1) and the model's calibration.

Writes an evaluation artifact under ``<paths.root>/evaluations/<id>/`` with Table I(a)
(kinematic RMSE per axis, mm) and I(b) (torque RMSE per motor, N·m) for the train and test
splits as CSV, Markdown and LaTeX; the same tables against the noiseless truth and for the
uncorrected approximate model; the test-set NLL and ±1/2/3σ coverage; a calibration plot
and a predicted-vs-measured plot (each PNG and PDF); and ``metrics.json`` with every number.

An evaluation that exists for the request (its id: the model, the dataset and every
option that changes a result, ``evaluation_identity``) is found before any test runs,
verified and reused: its calibration targets are printed and nothing is computed or
written (so it works on a read-only store).

Beside Table I, for every posterior of the kinematic model (mean-field, Laplace where the
model has it), three tests of σ_P off the data: the held-out curve (``heldout``,
``evaluation/heldout.py``, retrained on the model's own training dataset, never on the
evaluated one), self-motion scans (``selfmotion``, ``evaluation/selfmotion.py``) and stored
closed-loop runs (``runs``, ``evaluation/closedloop.py``), each with a table and a figure,
and the calibration targets (``targets.csv``/``.md``/``.tex``, printed). The first two are
the paper's robot's tests: ``paper_tests=auto`` turns them off, with a note, on imported
data (``evaluation/paper_tests.py``). Rows with NaN/inf in a group's columns are
dropped with a warning and counted in ``metrics.json``.
"""

from __future__ import annotations

import dataclasses
import json
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pandas as pd
from omegaconf import DictConfig, OmegaConf
from rich.console import Console

from himpc_cli.bnn.stage_config import LaplaceSettings
from himpc_cli.config.schema import EvaluateModelStageConfig
from himpc_cli.errors import UserError
from himpc_cli.evaluation.closedloop import StoredRun, evaluate_runs, load_stored_run, resolve_runs
from himpc_cli.evaluation.config import GPBaselineConfig, SelfMotionConfig
from himpc_cli.evaluation.gp_baseline import GPResult, fit_predict
from himpc_cli.evaluation.heldout import check_heldout, run_heldout
from himpc_cli.evaluation.metrics import (
    CALIBRATION_LEVELS,
    GroupPrediction,
    coverage,
    gaussian_nll,
    predict_group,
    rmse,
    sigma_coverage,
)
from himpc_cli.evaluation.mlp_ensemble import fit_predict as fit_mlp
from himpc_cli.evaluation.model_card import model_card
from himpc_cli.evaluation.paper_tests import is_imported, paper_tests
from himpc_cli.evaluation.posteriors import laplace_settings, posterior_names
from himpc_cli.evaluation.selfmotion import evaluate_scans, sample_starts, self_motion_scans
from himpc_cli.evaluation.stats import PostureDistance
from himpc_cli.evaluation.targets import evaluate_targets, targets_table
from himpc_cli.evaluation.tip import TipPredictor, tip_predictor
from himpc_cli.models.artifact import LearnedGroup, LearnedModel, load_model
from himpc_cli.models.columns import check_columns_present, finite_rows, group_arrays
from himpc_cli.report.figures_model import (
    calibration_figure,
    coverage_curves_figure,
    predicted_vs_measured_figure,
)
from himpc_cli.report.figures_ood import closedloop_figure, selfmotion_figure
from himpc_cli.report.paper_reference import TABLE_I
from himpc_cli.report.png import figure_files
from himpc_cli.report.tables import Table
from himpc_cli.robot.model import RobotModel
from himpc_cli.stages.train_bnn import train_split
from himpc_cli.store import ArtifactStore, content_id
from himpc_cli.tracking.setup import lineage_of

KIND = "evaluations"
MOTOR_LABELS = {
    "roll": "Roll",
    "elbow1": "Elbow 1",
    "elbow2": "Elbow 2",
    "pitch": "Pitch",
    "yaw": "Yaw",
}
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


PAPER_ROBOT = "micro_iges"
"""The simulated robot of the paper's Table I (its published rows are shown only for it)."""


def is_paper_robot(manifest: dict[str, Any]) -> bool:
    """Data of the paper's simulated robot (not an imported file of a robot so named)."""
    return manifest.get("robot", {}).get("name") == PAPER_ROBOT and manifest.get("source") != "file"


def rows_label(frame: pd.DataFrame, own: bool, paper: bool) -> str:
    """What the in-distribution rows are called in the tables: ``Table I test`` for the
    paper's robot's test split, else ``test split``, ``all rows`` (a dataset without a
    split) or ``evaluation set`` (another dataset than the model's)."""
    if not own:
        return "evaluation set"
    if "split" not in frame.columns:
        return "all rows"
    return "Table I test" if paper else "test split"


def _splits(frame: pd.DataFrame, own: bool = True) -> dict[str, pd.DataFrame]:
    """Rows per Table I row: the model's own dataset by its split (all rows if it has
    none); another dataset is one evaluation set of all its rows."""
    if not own:
        return {"Evaluation set": frame}
    if "split" not in frame.columns:
        return {"All data": frame}
    return {
        "Train set": frame[frame["split"] == "train"],
        "Test set": frame[frame["split"] == "test"],
    }


GPFit = Callable[[str, LearnedGroup, pd.DataFrame], GPResult]
"""Fits a group's GP baseline and predicts the given rows."""


def _gp_rows(
    name: str,
    group: LearnedGroup,
    rows: pd.DataFrame,
    split: str,
    fit: GPFit,
    main: Table,
    calib: Table,
    scale: float,
) -> dict[str, Any]:
    """Adds the GP baseline's rows to Table I and the calibration table; its metrics."""
    result = fit(name, group, rows)
    pred = result.prediction
    err = rmse(pred.mean, pred.measured) * scale
    cov = sigma_coverage(pred)
    nll = gaussian_nll(pred)
    main.rows.append([f"{split}: ARD GP baseline", *err.tolist()])
    calib.rows.append(["mean NLL [nats] (ARD GP)", *nll.tolist()])
    calib.rows.append(["±2σ coverage (ARD GP)", *cov["2sigma"]])
    return {
        "rmse": err.tolist(),
        "nll": nll.tolist(),
        "coverage": cov,
        "n_train": result.n_train,
        "n_hyper": result.n_hyper,
        "length_scales": result.length_scales,
        "noise_std": (np.asarray(result.noise_std) * scale).tolist(),
        "seconds": result.seconds,
    }


def finite_frame(name: str, group: LearnedGroup, frame: pd.DataFrame) -> tuple[pd.DataFrame, int]:
    """The rows whose used columns are all finite, and how many were dropped."""
    used = group.columns.inputs + group.columns.targets + group.columns.baseline
    good = finite_rows(frame, used, f"{name} model", drop=True)
    return frame[good], int((~good).sum())


def evaluate_group(
    name: str,
    group: LearnedGroup,
    frame: pd.DataFrame,
    labels: list[str],
    own: bool = True,
    paper: bool = True,
    gp_fit: GPFit | None = None,
) -> tuple[dict[str, Table], dict[str, Any], GroupPrediction]:
    """Tables (by file stem) and metrics of one group on the dataset's splits (``own``:
    the model's training dataset; ``paper``: the paper's robot, whose published rows and
    injected noise are mentioned); with ``gp_fit`` the GP baseline's rows on the test
    (or evaluation) rows."""
    scale, unit = _unit(name)
    frame, dropped = finite_frame(name, group, frame)
    letter = "a" if name == "kinematic" else "b"
    what = "kinematic model" if name == "kinematic" else "dynamic model"
    note = (
        f"RMSE in {unit}; measurements include the injected noise (the paper's comparison)."
        if paper
        else f"RMSE in {unit} vs the measurements."
    )
    if not own:
        note += " Evaluation set: every row of a dataset the model was not trained on."
    main = Table(
        f"{f'Table I({letter}): ' if paper else ''}RMSE ({unit}) of the BNN {what} vs the "
        "measurements",
        ["", *labels],
        note=note,
    )
    vs_truth = Table(f"RMSE ({unit}) of the BNN {what} vs the noiseless truth", ["", *labels])
    approx = Table(
        f"RMSE ({unit}) of the uncorrected approximate model vs the measurements", ["", *labels]
    )
    metrics: dict[str, Any] = {"labels": labels, "unit": unit, "nonfinite_rows_dropped": dropped}
    test_pred: GroupPrediction | None = None
    test_rows, test_split = frame, "All data"
    for split, rows in _splits(frame, own).items():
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
        if key in ("test", "all", "evaluation"):
            test_pred, test_rows, test_split = pred, rows, split
    assert test_pred is not None
    reference = TABLE_I.get(name, {}) if paper else {}
    if reference and all(label in reference["Test set"] for label in labels):
        main.note += (
            " Rows '(paper)': the published values of the authors' V-REP "
            "simulation, for comparison of trends, not identical numbers."
        )
        for split, values in reference.items():
            main.rows.append([f"{split} (paper)", *[values[label] for label in labels]])
    noise_std = np.sqrt(group.bnn.noise_var) * scale
    metrics["noise_std"] = noise_std.tolist()
    metrics["evaluated_rows"] = test_split
    metrics["rmse_test_over_noise"] = (
        np.asarray(
            metrics.get("rmse_test", metrics.get("rmse_all", metrics.get("rmse_evaluation")))
        )
        / noise_std
    ).tolist()
    metrics["nll_test"] = gaussian_nll(test_pred).tolist()
    metrics["coverage_test"] = sigma_coverage(test_pred)
    metrics["calibration_levels"] = CALIBRATION_LEVELS.tolist()
    metrics["calibration_observed"] = coverage(test_pred, CALIBRATION_LEVELS).tolist()
    calib = Table(f"Calibration of the {what} on the {test_split.lower()}", ["", *labels])
    calib.rows.append(["mean NLL [nats]", *metrics["nll_test"]])
    for k in (1, 2, 3):
        nominal = metrics["coverage_test"][f"{k}sigma_nominal"][0]
        calib.rows.append(
            [f"±{k}σ coverage (nominal {nominal:.3f})", *metrics["coverage_test"][f"{k}sigma"]]
        )
    if gp_fit is not None:
        metrics["gp"] = _gp_rows(name, group, test_rows, test_split, gp_fit, main, calib, scale)
    tables = {
        "table_I": main,
        "approx_model_rmse": approx,
        "rmse_vs_truth": vs_truth,
        "calibration": calib,
    }
    return {stem: t for stem, t in tables.items() if t.rows}, metrics, test_pred


def _options(cfg: DictConfig) -> EvaluateModelStageConfig:
    """The typed stage config; options a caller left out (e.g. ``compare`` passing only
    the model) take their schema defaults."""
    merged = OmegaConf.merge(OmegaConf.structured(EvaluateModelStageConfig), cfg)
    return OmegaConf.to_object(merged)  # type: ignore[return-value]


def _robot_for(model: LearnedModel, what: str) -> RobotModel:
    try:
        return lineage_of(model).robot
    except UserError as exc:
        raise UserError(f"{what}: {exc}") from None


def _indistribution(
    group: LearnedGroup, frame: pd.DataFrame, own: bool = True
) -> dict[str, dict[str, Any]]:
    """Test-split (or evaluation-set) RMSE [mm], NLL and ±kσ coverage of every posterior
    of ``group``."""
    rows = _splits(frame, own).get("Test set", frame)
    out = {}
    for name in posterior_names(group.bnn):
        pred = predict_group(group, rows, name)
        out[name] = {
            "rmse_test": (rmse(pred.mean, pred.measured) * 1e3).tolist(),
            "nll_test": gaussian_nll(pred).tolist(),
            "coverage_test": sigma_coverage(pred),
        }
    return out


def _posterior_table(indist: dict[str, dict[str, Any]], labels: list[str], rows: str) -> Table:
    table = Table(
        f"Kinematic model on the {rows.lower()}, per posterior",
        ["", *labels],
        note="RMSE in mm vs the measurements; NLL in nats (SI units).",
    )
    for name, m in indist.items():
        table.rows.append([f"RMSE [mm] ({name})", *m["rmse_test"]])
        table.rows.append([f"mean NLL ({name})", *m["nll_test"]])
        for k in (1, 2, 3):
            table.rows.append([f"±{k}σ coverage ({name})", *m["coverage_test"][f"{k}sigma"]])
    return table


def evaluation_identity(
    model_id: str,
    dataset_id: str,
    held: int | None,
    opts: EvaluateModelStageConfig,
    run_ids: list[str],
) -> dict[str, Any]:
    """What the evaluation id is derived from: the model, the dataset and every option
    that changes a result (a disabled test's settings do not count)."""
    identity = {
        "model": model_id,
        "dataset": dataset_id,
        "heldout": held,
        "selfmotion": (dataclasses.asdict(opts.selfmotion) if opts.selfmotion.enabled else None),
        "runs": list(run_ids),
        "targets": dataclasses.asdict(opts.targets),
    }
    if opts.gp.enabled:
        identity["gp"] = dataclasses.asdict(opts.gp)
        if not opts.gp.all_rows:  # the identity of evaluations before the key existed
            identity["gp"].pop("all_rows")
    if opts.mlp.enabled:
        identity["mlp"] = dataclasses.asdict(opts.mlp)
    return identity


def baselines_for(
    opts: EvaluateModelStageConfig, manifests: list[dict[str, Any]]
) -> EvaluateModelStageConfig:
    """``opts`` with ``gp.enabled``, ``gp.all_rows`` and ``mlp.enabled`` decided where null:
    the GP for data collected by ``himpc collect``, the GP on all rows and the MLP ensemble
    for imported data (``manifests``: the model's training dataset and the evaluated
    dataset)."""
    imported = any(is_imported(m) for m in manifests)
    gp, mlp = opts.gp, opts.mlp
    if gp.enabled is None:
        gp = dataclasses.replace(gp, enabled=not imported)
    if gp.all_rows is None:
        gp = dataclasses.replace(gp, all_rows=imported)
    if mlp.enabled is None:
        mlp = dataclasses.replace(mlp, enabled=imported)
    return dataclasses.replace(opts, gp=gp, mlp=mlp)


def _model_cards(
    model: LearnedModel,
    frame: pd.DataFrame,
    train_frame: pd.DataFrame,
    data_manifest: dict[str, Any],
    opts: EvaluateModelStageConfig,
    label: str,
    out: _Outputs,
) -> None:
    """The model card of every group (BNN posteriors, before/after σ calibration, the
    fitted baselines) as ``model_card_<group>.*`` and in ``metrics['model_card']``."""
    cards = {}
    for name, group in model.groups.items():
        rows, _ = finite_frame(name, group, frame)
        baselines: dict[str, dict[str, Any]] = {}
        gp = out.metrics.get(name, {}).get("gp")
        if gp is not None:
            baselines["ARD GP"] = {**gp, "nll": gp["nll"], "coverage": gp["coverage"]}
        if opts.mlp.enabled and name in opts.gp.groups:
            start = time.perf_counter()
            train_rows, _ = finite_frame(name, group, train_split(train_frame))
            x_train, y_train = group_arrays(train_rows, group.columns)
            x_eval, _ = group_arrays(rows, group.columns)
            measured = rows[group.columns.targets].to_numpy(dtype=float)
            base = (
                rows[group.columns.baseline].to_numpy(dtype=float)
                if group.columns.baseline
                else None
            )
            fit = fit_mlp(x_train, y_train, x_eval, measured, base, opts.mlp)
            scale, _ = _unit(name)
            baselines[f"MLP ensemble ({opts.mlp.members})"] = {
                "rmse": (rmse(fit.prediction.mean, measured) * scale).tolist(),
                "nll": gaussian_nll(fit.prediction).tolist(),
                "coverage": sigma_coverage(fit.prediction),
                "seconds": fit.seconds,
            }
            out.timings["mlp_s"] = out.timings.get("mlp_s", 0.0) + time.perf_counter() - start
        labels = output_labels(name, group, data_manifest)
        table, metrics = model_card(name, group, rows, labels, model.manifest, label, baselines)
        out.add_table(table, f"model_card_{name}")
        cards[name] = metrics
    out.metrics["model_card"] = cards


def _warn(message: str) -> None:
    print(f"warning: {message}", file=sys.stderr)


@dataclass
class _Outputs:
    """What the evaluation collects: artifact files, metrics, tables to print, timings."""

    files: dict[str, bytes] = field(default_factory=dict)
    metrics: dict[str, Any] = field(default_factory=dict)
    printed: list[Table] = field(default_factory=list)
    timings: dict[str, float] = field(default_factory=dict)

    def add_table(self, table: Table, stem: str) -> None:
        self.files.update(table.files(stem))
        self.printed.append(table)


def gp_fitter(train_frame: pd.DataFrame, cfg: GPBaselineConfig) -> GPFit:
    """A GP baseline fit on the model's training rows (train split of its dataset)."""

    def fit(name: str, group: LearnedGroup, rows: pd.DataFrame) -> GPResult:
        train, _ = finite_frame(name, group, train_split(train_frame))
        x_train, y_train = group_arrays(train, group.columns)
        x_eval, _ = group_arrays(rows, group.columns)
        measured = rows[group.columns.targets].to_numpy(dtype=float)
        baseline = (
            rows[group.columns.baseline].to_numpy(dtype=float) if group.columns.baseline else None
        )
        return fit_predict(x_train, y_train, x_eval, measured, baseline, cfg)

    return fit


def _table_i(
    model: LearnedModel,
    frame: pd.DataFrame,
    data_manifest: dict[str, Any],
    out: _Outputs,
    own: bool = True,
    gp: GPFit | None = None,
    gp_groups: tuple[str, ...] = (),
) -> None:
    """Table I, the calibration tables and their figures of every group (default
    posterior); warns about and counts dropped non-finite rows."""
    curves, scatter = {}, {}
    paper = is_paper_robot(data_manifest)
    for name, group in model.groups.items():
        labels = output_labels(name, group, data_manifest)
        tables, group_metrics, test_pred = evaluate_group(
            name, group, frame, labels, own, paper, gp if name in gp_groups else None
        )
        if group_metrics["nonfinite_rows_dropped"]:
            _warn(
                f"{name} model: dropped {group_metrics['nonfinite_rows_dropped']} of "
                f"{len(frame)} rows with NaN/inf in its columns of dataset "
                f"{data_manifest['id']} (counted in metrics.json)"
            )
        out.metrics[name] = group_metrics
        for stem, table in tables.items():
            out.add_table(table, f"{stem}_{name}")
        curves[name] = (
            CALIBRATION_LEVELS,
            np.asarray(group_metrics["calibration_observed"]),
            labels,
        )
        scale, unit = _unit(name)
        scatter[name] = (test_pred, labels, scale, unit)
    out.files.update(figure_files("calibration", calibration_figure(curves)))
    out.files.update(figure_files("predicted_vs_measured", predicted_vs_measured_figure(scatter)))
    out.metrics["nonfinite_rows_dropped"] = {
        n: out.metrics[n]["nonfinite_rows_dropped"] for n in model.groups
    }


def _heldout_test(
    kin: LearnedGroup,
    kin_frame: pd.DataFrame,
    held: int,
    labels: list[str],
    laplace: LaplaceSettings,
    out: _Outputs,
) -> dict[str, Any]:
    result = run_heldout(kin, kin_frame, held, labels, laplace)
    out.timings["heldout_s"] = result.metrics["wall_seconds"]
    out.add_table(result.table, "heldout_kinematic")
    out.files.update(
        figure_files(
            "heldout_calibration",
            coverage_curves_figure(
                {
                    f"held-out trajectory {held} ({name})": (CALIBRATION_LEVELS, observed, labels)
                    for name, observed in result.curves.items()
                }
            ),
        )
    )
    return result.metrics


def _selfmotion_test(
    tip: TipPredictor,
    train_postures: np.ndarray,
    distance: PostureDistance,
    cfg: SelfMotionConfig,
    off_data: float,
    out: _Outputs,
) -> dict[str, Any]:
    start = time.perf_counter()
    starts = sample_starts(train_postures, cfg.n_postures, cfg.seed)
    scans = self_motion_scans(tip.robot.true, starts, distance.std, tip.robot.position_bounds, cfg)
    result = evaluate_scans(scans, tip, distance, cfg, off_data)
    for name, table in result.tables.items():
        out.add_table(table, f"selfmotion_{name}")
    out.files.update(
        figure_files("selfmotion", selfmotion_figure(result.points, result.metrics["bin_edges"]))
    )
    out.timings["selfmotion_s"] = time.perf_counter() - start
    return result.metrics


def _closed_loop_test(
    runs: list[StoredRun],
    tip: TipPredictor,
    distance: PostureDistance,
    off_data: float,
    model_id: str,
    out: _Outputs,
) -> dict[str, Any]:
    start = time.perf_counter()
    result = evaluate_runs(runs, tip, distance, off_data, model_id)
    out.add_table(result.table, "closedloop")
    out.files.update(figure_files("closedloop", closedloop_figure(result.points)))
    out.timings["closed_loop_s"] = time.perf_counter() - start
    return result.metrics


def _check_requests(
    opts: EvaluateModelStageConfig,
    model: LearnedModel,
    train_frame: pd.DataFrame,
    store: ArtifactStore,
) -> tuple[int | None, RobotModel | None, list[StoredRun]]:
    """The held-out curve (of the model's training dataset ``train_frame``), the robot (if
    a test needs it) and the runs of the requested tests; UserError for an impossible
    request, before any slow work starts."""
    kin = model.groups["kinematic"]
    held = check_heldout(opts.heldout, train_frame, model.dataset_id)
    robot = None
    if opts.selfmotion.enabled:
        robot = _robot_for(
            model, "selfmotion.enabled=true (set it false for models without a robot description)"
        )
        tip_predictor(kin, robot, "selfmotion")
    run_ids = resolve_runs(store, list(opts.runs))
    stored_runs: list[StoredRun] = []
    if run_ids:
        robot = robot or _robot_for(model, "runs")
        tip_predictor(kin, robot, "runs")
        stored_runs = [load_stored_run(store, r, model.robot_name, robot.n_motors) for r in run_ids]
    return held, robot, stored_runs


def _reused(store: ArtifactStore, eval_id: str) -> str:
    """The stored evaluation ``eval_id``, verified, reported and reused (nothing is
    computed or written); returns its id."""
    manifest = store.verify(KIND, eval_id)
    folder = store.path(KIND, eval_id)
    if "targets.md" in manifest.get("files", {}):  # checked by verify
        print((folder / "targets.md").read_text(encoding="utf-8").rstrip())
    print(f"evaluation {eval_id} exists: reused (nothing computed): {folder}")
    print(eval_id)
    return eval_id


def run_evaluate_model(cfg: DictConfig, store: ArtifactStore | None = None) -> str:
    """Evaluate ``cfg.model`` on its dataset (or ``cfg.dataset``); returns the evaluation id."""
    opts = _options(cfg)
    store = store or ArtifactStore(opts.paths.root)
    model: LearnedModel = load_model(store, str(opts.model))
    dataset_ref = str(opts.dataset) if opts.dataset else model.dataset_id
    frame, data_manifest = store.load_dataset(dataset_ref)
    data_robot = data_manifest.get("robot", {}).get("name", "unknown")
    if data_robot != model.robot_name:
        raise UserError(
            f"dataset {data_manifest['id']} is of robot '{data_robot}' but model "
            f"{model.model_id} was trained on robot '{model.robot_name}'"
        )
    for name, group in model.groups.items():
        check_columns_present(frame, group.columns, f"model {model.model_id} ({name})")
    kin = model.groups["kinematic"]
    own = data_manifest["id"] == model.dataset_id
    train_frame, train_manifest = (
        (frame, data_manifest) if own else store.load_dataset(model.dataset_id)
    )
    opts, paper_decision = paper_tests(opts, [train_manifest, data_manifest])
    opts = baselines_for(opts, [train_manifest, data_manifest])
    held, robot, stored_runs = _check_requests(opts, model, train_frame, store)
    run_ids = [r.run_id for r in stored_runs]
    identity = evaluation_identity(model.model_id, data_manifest["id"], held, opts, run_ids)
    eval_id = content_id(KIND, identity)
    if store.exists(KIND, eval_id):
        if paper_decision["note"]:
            print(paper_decision["note"])
        return _reused(store, eval_id)
    store.require_writable(KIND, eval_id)  # before the tests
    out = _Outputs()
    gp = gp_fitter(train_frame, opts.gp) if opts.gp.enabled else None
    _table_i(model, frame, data_manifest, out, own, gp, tuple(opts.gp.groups))
    kin_labels = output_labels("kinematic", kin, data_manifest)
    kin_frame, _ = finite_frame("kinematic", kin, frame)
    indist = _indistribution(kin, kin_frame, own)
    label = rows_label(frame, own, is_paper_robot(data_manifest))
    out.metrics["posteriors"] = {
        "available": list(posterior_names(kin.bnn)),
        "default": kin.bnn.default_posterior,
        "in_distribution": indist,
    }
    out.metrics["paper_tests"] = paper_decision
    out.add_table(_posterior_table(indist, kin_labels, label), "posteriors_kinematic")
    _model_cards(model, frame, train_frame, data_manifest, opts, label, out)
    model_rows, _ = finite_frame("kinematic", kin, train_split(train_frame))
    train_postures = model_rows[kin.columns.inputs].to_numpy(dtype=float)
    distance = PostureDistance(train_postures)
    off_data = float(opts.targets.off_data_distance)
    heldout = selfmotion = closed = None
    if held is not None:  # on the model's training dataset, never the evaluated one
        held_frame, _ = finite_frame("kinematic", kin, train_frame)
        heldout = _heldout_test(
            kin, held_frame, held, kin_labels, laplace_settings(model.manifest), out
        )
    if opts.selfmotion.enabled:
        assert robot is not None
        selfmotion = _selfmotion_test(
            tip_predictor(kin, robot, "selfmotion"),
            train_postures,
            distance,
            opts.selfmotion,
            off_data,
            out,
        )
    if stored_runs:
        assert robot is not None
        closed = _closed_loop_test(
            stored_runs, tip_predictor(kin, robot, "runs"), distance, off_data, model.model_id, out
        )
    out.metrics.update({"heldout": heldout, "selfmotion": selfmotion, "closed_loop": closed})
    metrics, files, timings = out.metrics, out.files, out.timings

    rows = evaluate_targets(
        list(posterior_names(kin.bnn)), indist, heldout, selfmotion, closed, rows_label=label
    )
    metrics["targets"] = rows
    metrics["timings"] = timings
    targets = targets_table(rows)
    files.update(targets.files("targets"))
    files["metrics.json"] = (json.dumps(metrics, indent=2, sort_keys=True) + "\n").encode()
    manifest = {
        "lineage": {"model": model.model_id, "dataset": data_manifest["id"], "runs": run_ids},
        "robot": model.manifest.get("robot", {}),
        "config": identity,
    }
    folder = store.write_artifact(KIND, eval_id, files, manifest)
    console = Console()
    if not console.is_terminal:  # piped or captured: wide enough for the wide tables
        console = Console(width=150)
    for table in out.printed:
        console.print(table.to_rich())
    console.print(targets.to_rich())
    ratio = ", ".join(f"{r:.2f}" for r in metrics["kinematic"]["rmse_test_over_noise"])
    console.print(f"kinematic {label} RMSE / noise std: {ratio}")
    if paper_decision["note"]:
        console.print(paper_decision["note"], highlight=False, soft_wrap=True)
    if timings:
        console.print("wall time: " + ", ".join(f"{k[:-2]} {v:.1f} s" for k, v in timings.items()))
    console.print(f"evaluation written to {folder}")
    print(eval_id)
    return eval_id
