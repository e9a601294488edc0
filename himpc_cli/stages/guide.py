"""The ``guide`` stage: uncertainty-guided data rounds for one task (beyond the paper,
whose conclusion leaves "the role of uncertainty reduction" to future work).

Round 0 tracks ``path`` with ``model`` (a normal ``track`` run: the track keys of this
config, ``stages/track.py``). Each round r = 1..K (``guide.rounds``) then

1. takes the executed θ and σ_P of the previous run's tracking steps (its log) and picks
   the centres: high-σ_P postures spread over the run (``collection/guided.py``);
2. plans the excitation around them (self-motions that hold the approximate tip, plus a
   tip-moving perturbation), every command checked against the position and velocity
   bounds and, on ``backend=hardware``, against the torque bounds tightened as the
   controllers tighten them (``controller.primary.sigma_factor`` σ_τ of the round's
   dynamic BNN, at most ``tightening_cap`` τ_M), before anything moves;
3. records it on the backend (true tip and torques, as ``collect`` records) as a dataset
   whose lineage names the run and the parent dataset (the model's);
4. stores the parent dataset plus the new samples as the merged dataset
   (``store.datasets.combine_frames``; lineage: both);
5. trains a model with the starting model's ``bnn`` config, seed and ``drop_nonfinite`` on
   the merged dataset (``train-bnn``), and tracks the path with it (the round's run).

Writes the immutable artifact ``<paths.root>/guides/guide-<id>/`` (id from the starting
model, the track identity without the model, ``guide`` without the dry-run keys, and the
seed; an existing one is verified and its table printed, nothing computed) with

* ``rounds.csv`` / ``rounds.md``: per round the dataset, model and run ids, samples
  (total and new), the true-tip error over the run's error window (mean |e| x/y/z, max
  ‖e‖ [mm]), mean and max ‖σ_P‖ along it [mm], fallback steps, completed;
* ``centres.csv``: per round and centre the run step, τ [s], ‖σ_P‖ [mm] and θ [rad].

Every intermediate artifact (datasets, models, runs) is an ordinary content-addressed
artifact, reused when it exists, so a rerun with more rounds computes only the new ones.
``guide.dry_run=true`` plans round 1 from a stored run (``guide.run``, else the round-0
run of this config) and prints its centres and checks: nothing moves, nothing is stored.
Prints the table and the guide id last.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from typing import Any

import numpy as np
import pandas as pd
from omegaconf import DictConfig, OmegaConf

from himpc_cli.backends.factory import closing_backend, make_backend, stage_log_dir
from himpc_cli.collection.guided import (
    Centres,
    GuidedPlan,
    check_torques,
    pick_centres,
    plan_guided,
)
from himpc_cli.collection.split import assign_split
from himpc_cli.comparison.runlog import TrackSeries, read_track_series
from himpc_cli.config.guide import GuideConfig
from himpc_cli.config.schema import TrackStageConfig, TrainBNNStageConfig
from himpc_cli.control.shapes import describe_path
from himpc_cli.errors import UserError
from himpc_cli.models.artifact import LearnedModel, load_model
from himpc_cli.report.tables import Table
from himpc_cli.stages.collect import column_names, simulate
from himpc_cli.stages.track import run_identity_for, run_track
from himpc_cli.stages.train_bnn import run_train_bnn
from himpc_cli.store import ArtifactStore, content_id
from himpc_cli.store.datasets import combine_frames
from himpc_cli.tracking.setup import control_models, lineage_of

KIND = "guides"
DRY_RUN_KEYS = ("dry_run", "run")
"""``guide`` keys that do not change the rounds, hence not the id."""
ROUND_KEYS = ("rounds",)
"""``guide`` keys that do not change one round's excitation (its dataset id)."""
MM = 1e3


@dataclass
class TrackedRound:
    """One round's run: its id, metrics and tracking steps over the error window."""

    run_id: str
    metrics: dict[str, Any]
    series: TrackSeries


def track_config(cfg: DictConfig, model_id: str) -> DictConfig:
    """The ``track`` config of a round: this config's track keys with ``model_id``."""
    keys = [k for k in cfg if k != "guide"]
    merged = OmegaConf.merge(OmegaConf.structured(TrackStageConfig), {k: cfg[k] for k in keys})
    merged.model = model_id
    return merged


def train_config(cfg: DictConfig, start: LearnedModel, dataset_id: str) -> DictConfig:
    """The ``train-bnn`` config of a round: the starting model's training identity (bnn,
    seed, drop_nonfinite) on ``dataset_id``; UserError if the model records none."""
    identity = start.manifest.get("config") or {}
    if not isinstance(identity.get("bnn"), dict):
        raise UserError(
            f"model: {start.model_id} records no training config (bnn); guide retrains with it"
        )
    values = {
        "bnn": identity["bnn"],
        "dataset": dataset_id,
        "seed": int(identity.get("seed", 0)),
        "drop_nonfinite": bool(identity.get("drop_nonfinite", False)),
        "paths": {"root": str(cfg.paths.root)},
    }
    return OmegaConf.merge(OmegaConf.structured(TrainBNNStageConfig), values)


def _read_run(store: ArtifactStore, run_id: str) -> TrackedRound:
    manifest = store.verify("runs", run_id)
    metrics = json.loads(store.read_file("runs", run_id, "metrics.json", manifest))
    series = read_track_series(store.read_file("runs", run_id, "log.mcap", manifest))
    return TrackedRound(
        run_id, metrics, series.tracking(int(metrics["error_window"]["first_step"]))
    )


def track_round(cfg: DictConfig, store: ArtifactStore, model_id: str) -> TrackedRound:
    """Track the path with ``model_id`` (``run_track``: reused when stored)."""
    track_cfg = track_config(cfg, model_id)
    run_track(track_cfg, store)
    return _read_run(store, content_id("runs", run_identity_for(track_cfg, model_id)))


def data_sigma(frame: pd.DataFrame, n_motors: int, bounds: np.ndarray) -> np.ndarray:
    """Per-motor standard deviation of a dataset's measured postures [rad] (n,), at least
    1e-3 of each position bound (the scale u = θ/σ of the excitation)."""
    theta = frame[[f"theta_{i}" for i in range(n_motors)]].to_numpy()
    return np.maximum(theta.std(axis=0), 1e-3 * bounds)


def _guide_plain(cfg: DictConfig, drop: tuple[str, ...]) -> dict[str, Any]:
    plain = OmegaConf.to_container(cfg.guide, resolve=True)
    return {k: v for k, v in plain.items() if k not in drop}


def _check_columns(frame: pd.DataFrame, n_motors: int, dataset_id: str) -> None:
    """The parent's columns are those an excitation records (UserError otherwise)."""
    expected = ["t", "trajectory", "split", *column_names(n_motors)[1:]]
    if list(frame.columns) != expected:
        extra = [c for c in frame.columns if c not in expected]
        missing = [c for c in expected if c not in frame.columns]
        raise UserError(
            f"model: its dataset {dataset_id} is not a simulated collection of this robot "
            f"(columns {'extra ' + ', '.join(extra[:4]) if extra else ''}"
            f"{' missing ' + ', '.join(missing[:4]) if missing else ''}); guide adds "
            "samples to collected data"
        )


@dataclass
class PlannedRound:
    """A round's centres and commands, before anything moves."""

    centres: Centres
    plan: GuidedPlan
    sigma: np.ndarray
    torque_ratio: float | None


def plan_round(
    cfg: DictConfig,
    model: LearnedModel,
    frame: pd.DataFrame,
    tracked: TrackedRound,
    round_index: int,
) -> PlannedRound:
    """Centres of ``tracked`` and the checked commands around them (module docstring;
    on ``backend=hardware`` also the 3σ torque check with ``model``'s dynamic BNN)."""
    guide: GuideConfig = OmegaConf.to_object(cfg.guide)
    robot = lineage_of(model).robot
    _check_columns(frame, robot.n_motors, model.dataset_id)
    sigma = data_sigma(frame, robot.n_motors, robot.position_bounds)
    series = tracked.series
    centres = pick_centres(series.t, series.theta, series.pred_sigma, guide.share, guide.centres)
    first = int(frame["trajectory"].max()) + 1 if len(frame) else 0
    plan = plan_guided(robot, centres, sigma, guide, first, int(cfg.seed), round_index)
    ratio = None
    if str(cfg.backend.kind) == "hardware":
        models = control_models(model, robot, cfg.get("posterior"), cfg.get("dynamic_posterior"))
        primary = cfg.controller.primary
        ratio = check_torques(
            models, plan, guide.sample_period, primary.sigma_factor, primary.tightening_cap
        )
    return PlannedRound(centres, plan, sigma, ratio)


def _dataset_manifest(
    parent: dict[str, Any], identity: dict[str, Any], **extra: Any
) -> dict[str, Any]:
    """A derived dataset's manifest: the parent's robot, noise and robot/noise config
    (which ``train-bnn`` and the lineage checks read) beside ``identity`` (what the id
    was hashed from), plus ``extra``."""
    config = parent.get("config") or {}
    return {
        "robot": parent.get("robot", {}),
        "noise": parent.get("noise", {}),
        **extra,
        "config": {"robot": config.get("robot"), "noise": config.get("noise"), **identity},
    }


def record_round(
    cfg: DictConfig,
    store: ArtifactStore,
    model: LearnedModel,
    tracked: TrackedRound,
    round_index: int,
) -> tuple[str, str, PlannedRound | None]:
    """Plan, record and merge round ``round_index``: (new dataset id, merged dataset id,
    the plan, or None when both datasets were stored already)."""
    frame, parent = store.load_dataset(model.dataset_id)
    parent_id = parent["id"]
    identity = {
        "guided": {
            "run": tracked.run_id,
            "parent": parent_id,
            "round": round_index,
            "guide": _guide_plain(cfg, DRY_RUN_KEYS + ROUND_KEYS),
            "backend": OmegaConf.to_container(cfg.backend, resolve=True),
            "seed": int(cfg.seed),
        }
    }
    new_id = store.dataset_id_for(identity)
    merged_identity = {"combined": [parent_id, new_id]}
    merged_id = store.dataset_id_for(merged_identity)
    planned = None
    if not store.exists("datasets", new_id):
        store.require_writable("datasets", new_id)
        planned = plan_round(cfg, model, frame, tracked, round_index)
        lineage = lineage_of(model)
        backend_cfg = OmegaConf.to_object(cfg.backend)
        guide: GuideConfig = OmegaConf.to_object(cfg.guide)
        try:
            backend = make_backend(
                backend_cfg,
                lineage.robot,
                lineage.noise,
                int(cfg.seed) + 1000 * round_index,
                stage_log_dir(backend_cfg, store.root, "guide"),
            )
        except ValueError as exc:
            raise UserError(f"backend: {exc}") from None
        with closing_backend(backend):
            new = simulate(
                lineage.robot,
                backend,
                planned.plan.segments,
                planned.plan.plans,
                guide.sample_period,
                0.0,
            )
        new.insert(
            2,
            "split",
            assign_split(len(new), guide.test_fraction, int(cfg.seed) + round_index, "guide"),
        )
        centres = planned.centres
        store.write_dataset(
            new_id,
            new,
            _dataset_manifest(
                parent,
                identity,
                source="guided",
                backend=str(cfg.backend.kind),
                seed=int(cfg.seed),
                lineage={"runs": tracked.run_id, "dataset": parent_id},
                centres={
                    "steps": centres.steps.tolist(),
                    "t": centres.t.tolist(),
                    "theta": centres.theta.tolist(),
                    "sigma_p_mm": (centres.sigma * MM).tolist(),
                    "samples": planned.plan.counts,
                },
                scale_rad=planned.sigma.tolist(),
                torque_ratio_max=planned.torque_ratio,
            ),
        )
        print(f"guide round {round_index}: {len(new)} new samples in dataset {new_id}")
    if not store.exists("datasets", merged_id):
        new_frame, _ = store.load_dataset(new_id)
        merged = combine_frames({parent_id: frame, new_id: new_frame})
        store.write_dataset(
            merged_id,
            merged,
            _dataset_manifest(
                parent,
                merged_identity,
                source="combined",
                lineage={"dataset": [parent_id, new_id]},
            ),
        )
    return new_id, merged_id, planned


def _row(
    round_index: int,
    model: LearnedModel,
    store: ArtifactStore,
    tracked: TrackedRound,
    new_samples: int,
) -> list[Any]:
    m = tracked.metrics
    sigma = np.linalg.norm(tracked.series.pred_sigma, axis=1) * MM
    sigma = sigma[np.isfinite(sigma)]
    err = m.get("err_mean_mm") or {}
    manifest = store.read_manifest("datasets", model.dataset_id)
    return [
        round_index,
        model.dataset_id,
        model.model_id,
        tracked.run_id,
        int(manifest.get("n_samples", 0)),
        new_samples,
        *(None if err.get(a) is None else float(err[a]) for a in ("x", "y", "z")),
        None if m.get("err_norm_max_mm") is None else float(m["err_norm_max_mm"]),
        float(sigma.mean()) if sigma.size else None,
        float(sigma.max()) if sigma.size else None,
        int(m.get("fallbacks") or 0),
        "yes" if m.get("completed") else "no",
    ]


HEADER = [
    "round",
    "dataset",
    "model",
    "run",
    "samples",
    "new samples",
    "mean |e| x [mm]",
    "mean |e| y [mm]",
    "mean |e| z [mm]",
    "max ‖e‖ [mm]",
    "mean ‖σ_P‖ [mm]",
    "max ‖σ_P‖ [mm]",
    "fallbacks",
    "completed",
]


def _centre_rows(round_index: int, centres: dict[str, Any]) -> list[list[Any]]:
    return [
        [round_index, k, int(step), float(t), float(s), " ".join(f"{v:.4g}" for v in theta)]
        for k, (step, t, s, theta) in enumerate(
            zip(
                centres["steps"], centres["t"], centres["sigma_p_mm"], centres["theta"], strict=True
            )
        )
    ]


CENTRE_HEADER = ["round", "centre", "run step", "τ [s]", "‖σ_P‖ [mm]", "θ [rad]"]


def guide_identity(cfg: DictConfig, model_id: str) -> dict[str, Any]:
    """The content identity of the guide artifact of ``cfg`` from model ``model_id``."""
    track = run_identity_for(track_config(cfg, model_id), model_id)
    return {
        "model": model_id,
        "track": {k: v for k, v in track.items() if k != "model"},
        "guide": _guide_plain(cfg, DRY_RUN_KEYS),
        "seed": int(cfg.seed),
    }


def dry_run(cfg: DictConfig, store: ArtifactStore, model: LearnedModel) -> None:
    """Plan round 1 from a stored run and print the centres: nothing moves or is stored."""
    ref = cfg.guide.run
    if ref is None:
        run_id = content_id(
            "runs", run_identity_for(track_config(cfg, model.model_id), model.model_id)
        )
        if not store.exists("runs", run_id):
            raise UserError(
                f"guide.dry_run: no stored run of model {model.model_id} with these track "
                "settings (run `himpc track` with them first, or set guide.run=<run id>)"
            )
    else:
        try:
            run_id = store.resolve("runs", str(ref))
        except UserError as exc:
            raise UserError(f"guide.run: {exc}") from None
        named = (store.read_manifest("runs", run_id).get("lineage") or {}).get("model")
        if named != model.model_id:
            raise UserError(f"guide.run: run {run_id} is of model {named}, not {model.model_id}")
    frame, _ = store.load_dataset(model.dataset_id)
    planned = plan_round(cfg, model, frame, _read_run(store, run_id), 1)
    c = planned.centres
    table = Table(
        f"guide dry run: round 1 from run {run_id} (backend {cfg.backend.kind})",
        ["centre", "run step", "τ [s]", "‖σ_P‖ [mm]", "samples", "θ [rad]"],
        [
            [k, int(s), float(t), float(sig * MM), n, " ".join(f"{v:.3f}" for v in th)]
            for k, (s, t, sig, n, th) in enumerate(
                zip(c.steps, c.t, c.sigma, planned.plan.counts, c.theta, strict=True)
            )
        ],
        note=f"selected share: ‖σ_P‖ ≥ {c.threshold * MM:.4f} mm",
    )
    print(table.to_markdown())
    steps = sum(len(p) for p in planned.plan.plans)
    print(
        f"planned: {steps} commands ({steps * cfg.guide.sample_period:.1f} s), every one "
        "within the position and velocity bounds"
        + (
            ""
            if planned.torque_ratio is None
            else f" and |Γ̃| + min({cfg.controller.primary.sigma_factor:g}σ_τ, κτ_M) ≤ τ_M "
            f"(largest share {planned.torque_ratio:.3f})"
        )
    )
    print("dry run: nothing moved, nothing stored")


def run_guide(cfg: DictConfig, store: ArtifactStore | None = None) -> str | None:
    """The guided rounds of ``cfg`` (module docstring); returns the guide id (None for a
    dry run)."""
    store = store or ArtifactStore(cfg.paths.root)
    start = load_model(store, str(cfg.model))
    if cfg.guide.dry_run:
        dry_run(cfg, store, start)
        return None
    guide_id = content_id(KIND, guide_identity(cfg, start.model_id))
    if store.exists(KIND, guide_id):
        manifest = store.verify(KIND, guide_id)
        print(store.read_file(KIND, guide_id, "rounds.md", manifest).decode())
        print(f"guide {guide_id} exists: reused (nothing computed)")
        print(guide_id)
        return guide_id
    store.require_writable(KIND, guide_id)
    model = start
    tracked = track_round(cfg, store, model.model_id)
    rows = [_row(0, model, store, tracked, 0)]
    centre_rows: list[list[Any]] = []
    ids: dict[str, list[str]] = {"models": [model.model_id], "runs": [tracked.run_id]}
    datasets = [model.dataset_id]
    for r in range(1, int(cfg.guide.rounds) + 1):
        new_id, merged_id, _ = record_round(cfg, store, model, tracked, r)
        new_manifest = store.read_manifest("datasets", new_id)
        centre_rows += _centre_rows(r, new_manifest["centres"])
        model_id = run_train_bnn(train_config(cfg, start, merged_id), store)
        model = load_model(store, model_id)
        tracked = track_round(cfg, store, model.model_id)
        rows.append(_row(r, model, store, tracked, int(new_manifest["n_samples"])))
        ids["models"].append(model.model_id)
        ids["runs"].append(tracked.run_id)
        datasets += [new_id, merged_id]
    table = Table(
        f"guided rounds: {describe_path(OmegaConf.to_container(cfg.path, resolve=True))}, "
        f"T = {float(cfg.path.duration):g} s, {cfg.controller.kind}, from model {start.model_id}",
        HEADER,
        rows,
        note="error and σ_P over each run's error window (true tip − reference); round 0 "
        "is the starting model",
    )
    centres = Table("guide centres", CENTRE_HEADER, centre_rows, digits=4)
    files = {
        "rounds.csv": table.to_csv().encode(),
        "rounds.md": (table.to_markdown() + "\n").encode(),
        "centres.csv": centres.to_csv().encode(),
    }
    manifest = {
        "lineage": {"models": ids["models"], "runs": ids["runs"], "dataset": datasets},
        "robot": start.manifest.get("robot", {}),
        "rounds": [dict(zip(HEADER, row, strict=True)) for row in rows],
        "config": guide_identity(cfg, start.model_id),
    }
    folder = store.write_artifact(KIND, guide_id, files, manifest)
    print(table.to_markdown())
    print(f"guide written to {folder}")
    print(guide_id)
    return guide_id
