"""The ``collect`` stage: drive the backend along the training circles and store a dataset.

The approximate model's inverse kinematics turns every tip target into motor commands
(paper IV-A-1: "the approximated initial model provides the motor commands"); the backend
executes them one command period at a time and its observations become the samples. All
targets are solved before the backend moves, so an unreachable target stops the stage
before anything is simulated or written. A dataset that exists for the config is
verified and reused before anything is planned or run. On ``backend=hardware`` the
session log goes to ``<paths.root>/logs/collect-<UTC time>-<pid>/`` (``backend.log_dir``
if set) and stays there, a failed collect's too; the fault message names it.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pandas as pd
from omegaconf import DictConfig, OmegaConf
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

from himpc_cli.backends.base import Backend, Observation
from himpc_cli.backends.factory import closing_backend, make_backend, stage_log_dir
from himpc_cli.collection.circles import Segment, collection_segments, quintic
from himpc_cli.collection.cover import (
    PilotCorrection,
    cover_passes,
    pass_postures,
    path_coverage,
    plan_cover,
)
from himpc_cli.collection.hysteresis import add_direction_columns
from himpc_cli.collection.split import assign_split
from himpc_cli.config.collection import CirclesXYCollectionConfig, CoverCollectionConfig
from himpc_cli.config.path_group import PAPER_PATHS, load_path_configs, path_identities
from himpc_cli.control.config import PathConfig
from himpc_cli.errors import UserError
from himpc_cli.robot.ik import IKSettings, PostureIK, UnreachableTargetError
from himpc_cli.robot.model import RobotModel
from himpc_cli.store import ArtifactStore

AXES = ("x", "y", "z")
SETTLE_TIME = 0.5
"""Hold at the first target before recording starts [s]."""


def _as_object(node: Any) -> Any:
    return OmegaConf.to_object(node) if isinstance(node, DictConfig) else node


def plan_commands(
    robot: RobotModel,
    segments: list[Segment],
    ik_settings: IKSettings,
    period: float,
    axes: tuple[int, ...] = (0, 1, 2),
) -> list[np.ndarray]:
    """Motor commands [rad], one array (N_seg, n) per segment, from the approximate IK
    imposing the tip coordinates ``axes``, checked against the velocity bounds at the
    command ``period`` [s]."""
    ik = PostureIK(
        robot.approx, robot.position_bounds, ik_settings, robot.cfg.active_motors, axes=axes
    )
    theta = np.zeros(robot.n_motors)
    plans = []
    for segment in segments:
        try:
            plan = ik.solve_path(segment.targets, theta, far_start=not plans)
        except UnreachableTargetError as exc:
            raise UserError(
                f"collection {segment.name}: target unreachable by the approximate "
                f"model within the motor bounds: {exc}"
            ) from None
        previous = theta if plans else plan[0]  # the first point is reached by the approach
        speeds = np.abs(np.diff(np.vstack([previous, plan]), axis=0)) / period
        if np.any(speeds > robot.velocity_bounds):
            k, i = np.unravel_index(np.argmax(speeds / robot.velocity_bounds), speeds.shape)
            raise UserError(
                f"collection {segment.name}: point {k} needs motor {i} at "
                f"{speeds[k, i]:.1f} rad/s, beyond ±{robot.velocity_bounds[i]:g} "
                "rad/s; lengthen collection.sample_period or add samples"
            )
        plans.append(plan)
        theta = plan[-1]
    return plans


def _approach(theta_goal: np.ndarray, period: float, duration: float) -> np.ndarray:
    n = max(1, int(round(duration / period)))
    s = quintic(np.arange(1, n + 1) / n)[:, None]
    hold = int(round(SETTLE_TIME / period))
    return np.vstack([s * theta_goal[None, :], np.repeat(theta_goal[None, :], hold, axis=0)])


def _row(obs: Observation, command: np.ndarray, p_app: np.ndarray) -> list[float]:
    return [
        obs.time,
        *command,
        *obs.theta,
        *obs.theta_dot,
        *obs.tau,
        *obs.tau_true,
        *p_app,
        *obs.tip,
        *obs.tip_true,
    ]


def column_names(n_motors: int) -> list[str]:
    """Float columns of a simulated dataset, in row order."""
    motors = range(n_motors)
    return (
        ["t"]
        + [f"theta_cmd_{i}" for i in motors]
        + [f"theta_{i}" for i in motors]
        + [f"theta_dot_{i}" for i in motors]
        + [f"tau_{i}" for i in motors]
        + [f"tau_true_{i}" for i in motors]
        + [f"p_app_{a}" for a in AXES]
        + [f"p_{a}" for a in AXES]
        + [f"p_true_{a}" for a in AXES]
    )


def simulate(
    robot: RobotModel,
    backend: Backend,
    segments: list[Segment],
    plans: list[np.ndarray],
    period: float,
    approach_duration: float,
) -> pd.DataFrame:
    """Run the planned commands on the backend and return the recorded samples."""
    rows: list[list[float]] = []
    trajectories: list[int] = []
    n_recorded = sum(len(p) for s, p in zip(segments, plans, strict=True) if s.recorded)
    fk = robot.approx.casadi_functions[0]
    with Progress(
        TextColumn("[bold]collect[/] {task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TimeElapsedColumn(),
        transient=False,
    ) as progress:
        task = progress.add_task("approach", total=n_recorded)
        backend.reset()
        for command in _approach(plans[0][0], period, approach_duration):
            backend.step(command, period)
        for segment, plan in zip(segments, plans, strict=True):
            progress.update(task, description=segment.name)
            for command in plan:
                obs = backend.step(command, period)
                if segment.recorded:
                    p_app = np.asarray(fk(obs.theta)).ravel()
                    rows.append(_row(obs, command, p_app))
                    trajectories.append(segment.trajectory)
                    progress.advance(task)
    frame = pd.DataFrame(np.asarray(rows), columns=column_names(robot.n_motors))
    frame.insert(1, "trajectory", np.asarray(trajectories, dtype=np.int64))
    return frame


def model_error_summary(frame: pd.DataFrame) -> dict[str, float]:
    """Mean and max distance between the approximate-model tip and the true tip [mm]."""
    app = frame[[f"p_app_{a}" for a in AXES]].to_numpy()
    true = frame[[f"p_true_{a}" for a in AXES]].to_numpy()
    dist = np.linalg.norm(true - app, axis=1) * 1e3
    per_axis = np.abs(true - app) * 1e3
    return {
        "mean_mm": float(dist.mean()),
        "max_mm": float(dist.max()),
        **{f"mean_abs_{a}_mm": float(per_axis[:, i].mean()) for i, a in enumerate(AXES)},
    }


def _miss_mm(tips: np.ndarray, references: np.ndarray) -> dict[str, float]:
    dist = np.linalg.norm(tips - references, axis=1) * 1e3
    return {"mean_mm": float(dist.mean()), "max_mm": float(dist.max())}


def collect_cover(
    robot: RobotModel,
    collection: CoverCollectionConfig,
    paths: dict[str, PathConfig],
    ik_settings: IKSettings,
    backend: Backend,
    approach_duration: float = 0.0,
) -> tuple[pd.DataFrame, dict[str, Any]]:
    """The cover collection (``himpc_cli/collection/cover.py``) of ``paths`` (the configs
    of ``collection.paths``, by name): pilot passes that correct the commands from the
    measured tip, then the recorded run. Returns the samples and a record of the
    corrections (measured miss per run [mm] and how many samples' last step was rejected,
    true miss of the data [mm]), the excitation and the budget."""
    passes = cover_passes(collection, paths, robot, ik_settings)
    references = np.vstack([p.references for p in passes])
    counts = np.cumsum([len(p.references) for p in passes])[:-1]
    postures, sigma, excitation = pass_postures(robot, collection, ik_settings, passes)
    iterations = []
    correction = PilotCorrection(robot)
    period = collection.sample_period
    for iteration in range(collection.pilot_iterations + 1):
        plan = plan_cover(robot, collection, passes, postures, sigma, excitation)
        frame = simulate(robot, backend, plan.segments, plan.plans, period, approach_duration)
        measured = frame[[f"p_{a}" for a in AXES]].to_numpy()[plan.on_reference]
        iterations.append(_miss_mm(measured, references) | {"rejected": correction.rejected})
        if iteration == collection.pilot_iterations:
            break
        postures = correction.next_postures(postures, np.split(measured - references, counts))
    true_tips = frame[[f"p_true_{a}" for a in AXES]].to_numpy()[plan.on_reference]
    n_moves = sum(len(q) for s, q in zip(plan.segments, plan.plans, strict=True) if not s.recorded)
    record = {
        "passes": [
            {
                "name": p.name,
                "trajectory": p.trajectory,
                "n_samples": len(p.references),
                "from_home": p.from_home,
            }
            for p in passes
        ],
        "measured_miss_per_run": iterations,
        "true_miss": _miss_mm(true_tips, references),
        "coverage_sigma_rad": plan.sigma.tolist(),
        "excitation_peak_sigma": plan.excitation.tolist(),
        "budget": {
            "n_samples": len(frame),
            "coverage": int(
                sum(len(p.references) + p.from_home for p in passes if p.excitation < 0)
            ),
            "from_home": int(sum(p.from_home for p in passes)),
            "excitation": int(sum(len(p.references) for p in passes if p.excitation >= 0)),
            "backend_runs": collection.pilot_iterations + 1,
            "simulated_s_per_run": float((len(frame) + n_moves) * period),
        },
    }
    return frame, record


def _collect_backend(cfg: DictConfig, robot: RobotModel, store: ArtifactStore) -> Backend:
    """The configured backend; a hardware session logs to
    ``<paths.root>/logs/collect-<UTC time>-<pid>/`` unless ``backend.log_dir`` is set."""
    backend_cfg = _as_object(cfg.backend)
    try:
        return make_backend(
            backend_cfg,
            robot,
            _as_object(cfg.noise),
            int(cfg.seed),
            stage_log_dir(backend_cfg, store.root, "collect"),
        )
    except ValueError as exc:  # a setting the backend's own checks refuse
        raise UserError(f"backend: {exc}") from None


def run_collect(cfg: DictConfig, store: ArtifactStore | None = None) -> str:
    """Collect a dataset for the composed ``collect`` config; returns its id."""
    store = store or ArtifactStore(cfg.paths.root)
    config_dict = OmegaConf.to_container(cfg, resolve=True)
    collection = _as_object(cfg.collection)
    covered = isinstance(collection, CoverCollectionConfig)
    # the covered paths by content: a user's path config of the same name but another
    # shape must not reuse this dataset
    paths = load_path_configs(collection.paths if covered else PAPER_PATHS, "collection.paths")
    identity = dict(config_dict)
    if covered:
        identity["covered_paths"] = path_identities(paths)
    dataset_id = store.dataset_id_for(identity)
    if store.exists("datasets", dataset_id):
        store.load_dataset(dataset_id)  # verifies checksums before it is reused
        print(f"dataset {dataset_id} already exists for this config; reusing it")
        print(dataset_id)
        return dataset_id
    store.require_writable("datasets", dataset_id)  # before minutes of simulation
    robot = RobotModel(_as_object(cfg.robot))
    cover: dict[str, Any] | None = None
    if covered:
        with closing_backend(_collect_backend(cfg, robot, store)) as backend:
            frame, cover = collect_cover(robot, collection, paths, _as_object(cfg.ik), backend)
    else:
        segments = collection_segments(collection)
        axes = tuple(getattr(collection, "controlled_axes", (0, 1, 2)))
        plans = plan_commands(robot, segments, _as_object(cfg.ik), collection.sample_period, axes)
        with closing_backend(_collect_backend(cfg, robot, store)) as backend:
            frame = simulate(
                robot,
                backend,
                segments,
                plans,
                collection.sample_period,
                collection.approach_duration,
            )
    if isinstance(collection, CirclesXYCollectionConfig):
        frame = add_direction_columns(frame, robot.n_motors)
    frame.insert(2, "split", assign_split(len(frame), collection.test_fraction, int(cfg.seed)))
    summary = model_error_summary(frame)
    manifest = {
        "source": "simulation",
        "backend": cfg.backend.kind,
        "seed": int(cfg.seed),
        "robot": robot.describe(),
        "noise": OmegaConf.to_container(cfg.noise, resolve=True),
        "n_samples": len(frame),
        "split": {
            "train": int((frame["split"] == "train").sum()),
            "test": int((frame["split"] == "test").sum()),
        },
        "approx_model_error": summary,
        "path_coverage": path_coverage(
            frame[[f"p_true_{a}" for a in AXES]].to_numpy(),
            np.asarray(robot.true.tip_positions(np.zeros(robot.n_motors))).ravel(),
            paths,
        ),
        "config": config_dict,
    }
    if cover is not None:
        manifest["cover"] = cover
        manifest["covered_paths"] = identity["covered_paths"]
    store.write_dataset(dataset_id, frame, manifest)
    print(
        f"approximate-model tip error along the collection: mean {summary['mean_mm']:.2f} "
        f"mm, max {summary['max_mm']:.2f} mm"
    )
    for name, entry in manifest["path_coverage"].items():
        print(
            f"path {name}: reference to the nearest true tip of the data mean "
            f"{entry['mean_mm']:.2f} mm, max {entry['max_mm']:.2f} mm"
        )
    if cover is not None:
        misses = ", ".join(
            f"{m['mean_mm']:.2f}/{m['max_mm']:.2f}" for m in cover["measured_miss_per_run"]
        )
        print(f"cover: measured miss of the references per backend run (mean/max mm): {misses}")
    print(dataset_id)
    return dataset_id
