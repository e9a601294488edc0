"""The ``track`` stage: run a controller along a reference path on the backend in closed
loop and store the run (paper IV-A-2: Table II, Figs. 3-4).

The robot and the measurement noise of the simulation come from the model's lineage (the
config its training data was collected with); the backend from the ``backend`` group. A
model whose kinematic group takes command directions (``bnn=micro_iges_real_dir``)
drives the controller of the held direction (``tracking/direction.py``; the metrics
count its ``direction_switches``).
Writes the immutable artifact ``<paths.root>/runs/run-<id>/`` (id from the model id and
the resolved controller — only the settings its kind uses —, path, backend, run settings
and seed; an existing run is found before anything is built or run, verified and
reused: "run <id> exists: reused (nothing computed)"):

* ``log.mcap``: one message per control step per channel (``tracking/runlog.py``);
* ``config.yaml``: the resolved stage config;
* ``metrics.json``: every metric (``tracking/metrics.py`` defines them);
* ``table_II.csv`` (one wide row: this run, plus the paper's row when the path is the
  paper's), ``table_II.md``/``.tex`` (parts (a) and (b)), ``summary.md``;
* ``path.png`` (Fig. 3 style) and ``uncertainty.png`` (Fig. 4 style), each also as PDF;
* ``hardware_session.mcap`` (``backend=hardware`` only): the backend's session log (every
  SYNC cycle's drive and tracker readings, the bring-up, a safety stop and its quick stop),
  finished when the backend closed; a copy of the session's own log, which stays in
  ``<paths.root>/logs/track-<UTC time>-<pid>/`` (``backend.log_dir`` if set), so a
  run that is not stored (Ctrl-C, an error) keeps its log there too.

A path with a point the approximate model cannot reach within the motor bounds stops the
stage before anything runs (``run.workspace_check_step``), and so does a store that cannot
be written (``ArtifactStore.require_writable``); a run the scaling factor holds back
until the safety cap (``run.max_time_factor`` · T), or a run stopped by a fault inside
the loop (an exception of the controller, the backend or the models, non-finite values,
a storm of rejected commands: ``tracking/loop.py``), is stored with ``completed: false``,
its ``stop_reason`` and (for a fault) ``fault`` = {kind, step, time, message} in the
manifest and metrics, with the log up to the fault, and the stage says so (exit 0: the
run was stored). A Ctrl-C / SIGTERM during the loop stores nothing. The stage prints the
Table II rows and the run id last, and returns the sweep objective J [mm] (``objective``),
the value a Hydra sweeper (e.g. Optuna) minimises:

    J = e + P_inc · [not completed] · (2 − τ_end / T) + P_viol · n_viol
          + P_fb · n_fallback + P_rej · n_rejected

with e the mean tip error norm over the error window [mm] (over every tracking step if
the window is empty; ``NO_ERROR_MM`` if the run has no tracking step), τ_end the path
time reached [s], n_viol the number of (bound kind, motor) pairs whose true position,
velocity or torque exceeded its bound, n_fallback the tracking steps not driven by the
controller's nominal plan, n_rejected the tracking commands the backend rejected, and the
constants ``INCOMPLETE_PENALTY_MM`` = 1000, ``VIOLATION_PENALTY_MM`` = 100,
``FALLBACK_PENALTY_MM`` = 0.1, ``REJECTED_PENALTY_MM`` = 1 [mm]. A clean run (completed,
no violation, fallback or rejection) returns e itself; J is always finite, so an
incomplete or unsafe trial ranks behind every clean one instead of failing the sweep. A
multirun job whose stage raises a ``UserError`` (bad config, unreachable path: nothing
run) returns ``FAILED_RESULT`` = 1e9 to the sweeper (``hydra_bridge``), above any run's
J: with None the Optuna sweeper marks the trial FAIL and, when no trial completed, aborts
with a traceback (``best_trial``); the job is still reported FAILED and the command exits
2.
"""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path
from typing import Any

import numpy as np
from omegaconf import DictConfig, OmegaConf
from rich.console import Console

from himpc_cli.backends.factory import closing_backend, make_backend, stage_log_dir
from himpc_cli.control import make_path
from himpc_cli.control.config import PathConfig
from himpc_cli.control.models import ControlModels
from himpc_cli.control.paths import ReferencePath
from himpc_cli.control.shapes import describe_path, normalise_path, path_identity
from himpc_cli.errors import UserError
from himpc_cli.models.artifact import load_model
from himpc_cli.report.png import figure_files
from himpc_cli.robot.model import RobotModel
from himpc_cli.store import ArtifactStore, content_id
from himpc_cli.tracking.config import ControllerConfig, TrackSettings, run_identity
from himpc_cli.tracking.direction import (
    DirectionHeldController,
    direction_control,
    has_direction_inputs,
)
from himpc_cli.tracking.figures import path_figure, uncertainty_figure
from himpc_cli.tracking.foxglove import path_polyline
from himpc_cli.tracking.loop import run_track_loop
from himpc_cli.tracking.metrics import (
    CONTROL_LABELS,
    compute_metrics,
    paper_row,
    summary_table,
    table_ii,
)
from himpc_cli.tracking.prerun import branch_posture, data_coverage, motor_limit_check
from himpc_cli.tracking.reach import ReachReport, learned_reach, true_reach
from himpc_cli.tracking.runlog import run_log_mcap
from himpc_cli.tracking.setup import (
    check_workspace,
    control_models,
    controller_compiler,
    home_posture,
    lineage_of,
    make_controller,
    start_posture,
)

KIND = "runs"
SESSION_LOG = "hardware_session.mcap"
"""File of a hardware run's backend session log in the run artifact."""


INCOMPLETE_PENALTY_MM = 1000.0
"""Objective penalty of a run stopped at the safety cap, plus as much again times the
fraction of the path not tracked [mm]."""
VIOLATION_PENALTY_MM = 100.0
"""Objective penalty per (bound kind, motor) whose true value exceeded its bound [mm]."""
FALLBACK_PENALTY_MM = 0.1
"""Objective penalty per tracking step not driven by the nominal plan [mm]."""
REJECTED_PENALTY_MM = 1.0
"""Objective penalty per tracking command the backend rejected [mm]."""
NO_ERROR_MM = 1.0e6
"""The error term of a run without any tracking step [mm]."""
FAILED_RESULT = 1.0e9
"""The objective a failed multirun job returns to the sweeper [mm] (nothing was run)."""


def primary_metric(metrics: dict[str, Any]) -> float:
    """Mean tip error norm over the error window [mm] (over every tracking step if the
    window is empty; ``NO_ERROR_MM`` without any)."""
    value = metrics.get("err_norm_mean_mm")
    if value is None:
        value = metrics.get("err_norm_mean_all_mm")
    if value is None or not math.isfinite(float(value)):
        return NO_ERROR_MM
    return float(value)


def objective(metrics: dict[str, Any]) -> float:
    """The sweep objective J [mm] of a run's metrics (module docstring); finite."""
    value = primary_metric(metrics)
    if not metrics.get("completed", False):
        duration = float(metrics.get("T") or 0.0)
        reached = float(metrics.get("path_time_end") or 0.0)
        untracked = 1.0 - min(max(reached / duration, 0.0), 1.0) if duration > 0 else 1.0
        value += INCOMPLETE_PENALTY_MM * (1.0 + untracked)
    violations = metrics.get("n_violations")
    if violations is None:  # metrics written before n_violations existed
        violations = sum(bool(v) for vs in (metrics.get("violations") or {}).values() for v in vs)
    value += VIOLATION_PENALTY_MM * int(violations)
    value += FALLBACK_PENALTY_MM * int(metrics.get("fallbacks") or 0)
    rejected = metrics.get("rejected_track_commands", metrics.get("rejected_commands"))
    value += REJECTED_PENALTY_MM * int(rejected or 0)
    return float(value)


def _reach_checks(
    path: ReferencePath,
    models: ControlModels,
    robot: RobotModel,
    theta_start: np.ndarray,
    settings: TrackSettings,
    simulated: bool,
) -> dict[str, float | None]:
    """The reach of P̃ along the path and, on the simulation (whose true tool is known), of
    the true tool: a stage warning where either misses the reference by more than
    ``run.reach_tolerance``, and the ``*_reach_*`` metrics [mm, s]."""
    if settings.workspace_check_step <= 0.0 or settings.reach_tolerance <= 0.0:
        return {}
    checks: list[tuple[str, str, ReachReport]] = [
        (
            "learned",
            "the BNN-corrected model",
            learned_reach(path, models, theta_start, settings.workspace_check_step),
        )
    ]
    if simulated:
        checks.append(
            (
                "true",
                "the simulated tool",
                true_reach(
                    path,
                    robot.true,
                    robot.position_bounds,
                    theta_start,
                    settings.workspace_check_step,
                ),
            )
        )
    metrics: dict[str, float | None] = {}
    for key, what, reach in checks:
        first_miss = reach.first_beyond(settings.reach_tolerance)
        gap, at = reach.worst()
        metrics[f"{key}_reach_gap_max_mm"] = gap * 1e3
        metrics[f"{key}_reach_first_miss_s"] = first_miss
        if first_miss is not None:
            print(
                f"warning: path: from τ = {first_miss:.1f} s {what} cannot reach the "
                f"reference (up to {gap * 1e3:.2f} mm at τ = {at:.1f} s)",
                file=sys.stderr,
            )
    return metrics


def _report(console: Console, metrics: dict[str, Any], path_cfg: PathConfig) -> None:
    a, b, _ = table_ii(
        metrics,
        path_cfg.shape,
        paper_row(
            path_cfg.shape,
            path_cfg.size,
            path_cfg.duration,
            metrics["controller"],
            len(metrics["motors"]),
        ),
    )
    for table in (a, b, summary_table(metrics)):
        console.print(table.to_rich())
    if not metrics["completed"]:
        console.print(f"[bold yellow]run incomplete:[/] {metrics['stop_reason']}")


def _files(
    record: Any,
    metrics: dict[str, Any],
    path_cfg: PathConfig,
    cfg: DictConfig,
    metadata: dict[str, str],
    robot: RobotModel,
    path: ReferencePath,
) -> dict[str, bytes]:
    paper = paper_row(
        path_cfg.shape,
        path_cfg.size,
        path_cfg.duration,
        metrics["controller"],
        len(metrics["motors"]),
    )
    a, b, wide = table_ii(metrics, path_cfg.shape, paper)
    kind = metrics["controller"]
    title = f"{CONTROL_LABELS[kind]}, {describe_path(vars(path_cfg))}, T = {path_cfg.duration:g} s"
    return {
        "log.mcap": run_log_mcap(record, metadata, robot, path_polyline(path)),
        "config.yaml": OmegaConf.to_yaml(
            OmegaConf.create(OmegaConf.to_container(cfg, resolve=True))
        ).encode(),
        "metrics.json": (json.dumps(metrics, indent=2, sort_keys=True) + "\n").encode(),
        "table_II.csv": wide.to_csv().encode(),
        "table_II.md": (a.to_markdown() + "\n" + b.to_markdown()).encode(),
        "table_II.tex": (a.to_latex() + "\n" + b.to_latex()).encode(),
        "summary.md": summary_table(metrics).to_markdown().encode(),
        **figure_files(
            "path", path_figure(record, kind, title, int(metrics["error_window"]["first_step"]))
        ),
        **figure_files("uncertainty", uncertainty_figure(record, kind, title)),
    }


def run_identity_for(cfg: DictConfig, model_id: str) -> dict[str, Any]:
    """The content identity of the track run of ``cfg`` with model ``model_id`` (the run
    id is ``content_id("runs", identity)``). Raises ``UserError`` for a path that cannot
    be tracked."""
    controller_cfg: ControllerConfig = OmegaConf.to_object(cfg.controller)
    path_cfg: PathConfig = OmegaConf.to_object(cfg.path)
    plain = OmegaConf.to_container(cfg, resolve=True)
    try:
        path_id = path_identity(path_cfg, plain["path"])
    except ValueError as exc:
        raise UserError(str(exc)) from None
    identity = {
        "model": model_id,
        "controller": controller_cfg.effective(plain["controller"]),
        "path": path_id,
        "backend": plain["backend"],
        "run": run_identity(plain["run"]),
        "seed": int(cfg.seed),
    }
    posterior, dynamic_posterior = cfg.get("posterior"), cfg.get("dynamic_posterior")
    if posterior is not None:  # only when set, so runs of the default keep their ids
        identity["posterior"] = str(posterior)
    if dynamic_posterior is not None:
        identity["dynamic_posterior"] = str(dynamic_posterior)
    return identity


def run_track(cfg: DictConfig, store: ArtifactStore | None = None) -> float:
    """Track ``cfg.path`` with ``cfg.controller`` using ``cfg.model``; returns the sweep
    objective J [mm] (``objective``; prints the run id last)."""
    store = store or ArtifactStore(cfg.paths.root)
    console = Console()
    if not console.is_terminal:  # piped or captured: wide enough for Table II(b)
        console = Console(width=150)
    model = load_model(store, str(cfg.model))
    controller_cfg: ControllerConfig = OmegaConf.to_object(cfg.controller)
    path_cfg: PathConfig = OmegaConf.to_object(cfg.path)
    settings: TrackSettings = OmegaConf.to_object(cfg.run)
    lineage = lineage_of(model)
    plain = OmegaConf.to_container(cfg, resolve=True)
    identity = run_identity_for(cfg, model.model_id)
    posterior, dynamic_posterior = cfg.get("posterior"), cfg.get("dynamic_posterior")
    run_id = content_id(KIND, identity)
    if store.exists(KIND, run_id):
        metrics = json.loads(
            store.read_file(KIND, run_id, "metrics.json", store.verify(KIND, run_id))
        )
        _report(console, metrics, path_cfg)
        if metrics.get("fault"):
            console.print(
                f"the stored run was stopped by a fault; `himpc store move-aside "
                f"{run_id} --root {store.root}` lets this command run it again"
            )
        print(f"run {run_id} exists: reused (nothing computed)")
        print(run_id)
        return objective(metrics)
    store.require_writable(KIND, run_id)  # before the closed loop

    robot = lineage.robot
    if has_direction_inputs(model):  # bnn=micro_iges_real_dir: directions held (direction.py)
        models, controller = direction_control(
            model, robot, controller_cfg, posterior, dynamic_posterior
        )
    else:
        compiler = controller_compiler(controller_cfg, store.root, model.model_id)
        models = control_models(model, robot, posterior, dynamic_posterior, compiler)
        controller = make_controller(controller_cfg, models)
    try:
        path = make_path(path_cfg)
    except ValueError as exc:
        raise UserError(str(exc)) from None
    theta_start = check_workspace(path, robot, settings.workspace_check_step)
    if path.cfg.start == "on_path":
        theta_start, _ = start_posture(path, robot, models, theta_start, settings)
    reach_metrics = _reach_checks(
        path, models, robot, theta_start, settings, simulated=str(cfg.backend.kind) == "dart"
    )
    positioned = None
    if path.cfg.start == "home":
        theta_start = home_posture(path, robot, models, settings.home_roll)
        if settings.home_branch == "data":
            positioned = branch_posture(store, model.dataset_id, path, robot, models, settings)
    home = theta_start
    if positioned is not None:
        theta_start = positioned
    reach_metrics.update(motor_limit_check(path, robot, theta_start, settings))
    reach_metrics.update(data_coverage(store, model.dataset_id, path, robot))
    backend_cfg = OmegaConf.to_object(cfg.backend)
    try:
        backend = make_backend(
            backend_cfg,
            robot,
            lineage.noise,
            int(cfg.seed),
            stage_log_dir(backend_cfg, store.root, "track"),
        )
    except ValueError as exc:
        raise UserError(f"backend: {exc}") from None
    with closing_backend(backend):
        record = run_track_loop(
            backend,
            controller,
            models,
            path,
            theta_start,
            settings,
            console,
            positioned is not None,
        )
    session_log = getattr(backend, "session_log", None)  # hardware: its MCAP session log
    metrics = compute_metrics(
        record, models.bounds, controller_cfg.kind, path_cfg.start, settings, robot.motor_names
    )
    metrics["feedback"] = controller_cfg.feedback
    if path.cfg.start == "home":  # θ the run started from: 0, or the rolled straight tool
        metrics["home_posture"] = [float(v) for v in home]
    if positioned is not None:  # ... and the data-family posture it was positioned at
        metrics["home_positioned"] = [float(v) for v in positioned]
    metrics.update(reach_metrics)
    metrics["fault"] = record.fault
    if isinstance(controller, DirectionHeldController):
        metrics["direction_switches"] = controller.switches
    metadata = {
        "run": run_id,
        "model": model.model_id,
        "dataset": model.dataset_id,
        "controller": controller_cfg.kind,
        "path": path_cfg.shape,
        "completed": str(record.completed).lower(),
        "stop_reason": record.stop_reason,
        "fault": json.dumps(record.fault),
    }
    manifest = {
        "lineage": {"model": model.model_id, "dataset": model.dataset_id},
        "robot": model.manifest.get("robot", {}),
        "noise": lineage.noise.__dict__,
        "controller": controller_cfg.kind,
        "feedback": controller_cfg.feedback,
        "path": normalise_path(plain["path"]),
        "posterior": model.groups["kinematic"].bnn.resolve_posterior(posterior),
        "dynamic_posterior": model.groups["dynamic"].bnn.resolve_posterior(
            posterior if dynamic_posterior is None else dynamic_posterior
        ),
        "completed": record.completed,
        "stop_reason": record.stop_reason,
        "fault": record.fault,
        "primary_metric": {
            "err_norm_mean_mm": primary_metric(metrics),
            "objective": objective(metrics),
        },
        "config": identity,
    }
    files = _files(record, metrics, path_cfg, cfg, metadata, robot, path)
    if session_log is not None:
        files[SESSION_LOG] = Path(session_log).read_bytes()
        manifest["hardware_session"] = SESSION_LOG
    folder = store.write_artifact(KIND, run_id, files, manifest)
    _report(console, metrics, path_cfg)
    console.print(
        f"run written to {folder} (wall time {record.wall_time:.1f} s for "
        f"{metrics['n_steps']} steps)"
    )
    print(run_id)
    return objective(metrics)
