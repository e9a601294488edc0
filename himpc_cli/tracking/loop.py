"""The closed loop of a tracking run at the controller's period Δt.

1. ``backend.reset()``: the robot at rest in the straight home configuration θ = 0.
2. Approach (paths with ``start: on_path`` only): motor commands from home to the start
   posture ``theta_start`` (``setup.start_posture``: the BNN-corrected tip on P_d(0), in
   the posture family of the data; its residual |P̃(θ_start) − P_d(0)| is logged as the
   ``start`` event and ``RunRecord.start_residual``) with a quintic law at a fraction of
   the velocity bounds (``approach_commands``); logged with phase ``approach``, excluded
   from every metric. Paths with ``start: home`` start from the straight configuration
   ``theta_start`` (``setup.home_posture``): θ = 0, or rolled about the shaft, reached by
   the same kind of approach (the tip does not move); the initial positioning from there
   is part of the run (the metrics window excludes it, see ``metrics.py``).
3. Tracking: every Δt the controller gets the measured state (motor positions and
   velocities, and the measured tip for tip feedback) and the previous accepted
   command, returns ``theta_cmd`` and s; the backend runs one period towards
   ``theta_cmd``; then the path time advances, τ ← min(T, τ + s Δt) (``PathProgress``).
   The run ends when τ reaches T (T_act = the control time then) or at the safety cap of
   ``max_time_factor`` · T of control time (``completed = False``, with a message).
4. A ``CommandRejected`` from the backend (its last safety layer: outside the position
   bounds or beyond the velocity bounds) is logged as an event; the loop then holds the
   previous accepted command for the period. The path time still advances with the
   controller's s (a stateless controller such as the pseudo-inverse would otherwise
   compute the same rejected command forever).

5. Faults (``RunRecord.fault``; each is logged as a ``fault`` event and on ``/events``):
   an exception from the controller's step (a solver that raises:
   ``controller_error``), from the backend (``backend_error``; a ``CommandRejected`` is
   not one) or from the models evaluated at the measured state (``model_error``) stops
   the run at once, the robot holding the last accepted command. A non-finite command or
   scaling from the controller (``nonfinite_command``) is never sent: the previous
   accepted command is held for the period and the path time does not advance. Model
   outputs that are not finite at the measured state (``nonfinite_model``) are logged and
   the controller's (finite) command is still applied. Such steps and rejected commands
   are faulty steps; ``MAX_FAULT_STEPS`` faulty steps in a row (a NaN model, a
   CommandRejected storm) stop the run. A stopped run is returned with
   ``completed = False``, the fault and every step up to it, so the stage stores it as
   an incomplete run that can be inspected and compared. Ctrl-C / SIGTERM are not
   faults: they propagate and nothing is stored.

Each step is recorded AFTER the period: the observation at its end and the reference at
the advanced path time P_d(τ_{j+1}), the point the step's command was aiming for.
"""

from __future__ import annotations

import contextlib
import math
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from rich.console import Console
from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn
from threadpoolctl import threadpool_limits

from himpc_cli.backends.base import Backend, CommandRejected, Observation
from himpc_cli.control import (
    ControlDecision,
    ControlModels,
    ControlState,
    PathProgress,
    ReferencePath,
    approach_commands,
)
from himpc_cli.tracking.config import TrackSettings
from himpc_cli.tracking.setup import Controller

VECTOR_KEYS = (
    "reference",
    "target",
    "tip_true",
    "tip",
    "pred_tip",
    "pred_sigma",
    "plan_tip",
    "plan_sigma",
    "theta",
    "theta_dot",
    "theta_cmd",
    "theta_dot_cmd",
    "tau_true",
    "tau",
    "tau_pred",
    "sigma_tau",
    "plan_tau",
    "plan_sigma_tau",
    "slack",
    "disturbance",
)
"""Per-step vectors of a ``RunRecord`` (3 for tip quantities, n for motor quantities)."""
MAX_FAULT_STEPS = 10
"""Faulty steps in a row (non-finite command or model output, rejected command) after
which the loop stops the run [-]."""
FAULT_EVENT = "fault"
"""Event kind of every fault (``RunRecord.fault["kind"]`` says which)."""


class RunFault(Exception):
    """Stops the loop: ``kind`` (``controller_error``, ``backend_error``, ``model_error``,
    ``nonfinite_command``, ``nonfinite_model``, ``command_rejected``) and a message."""

    def __init__(self, kind: str, message: str) -> None:
        super().__init__(message)
        self.kind = kind
        self.message = message


def _backend_kind(exc: BaseException) -> str:
    """Fault kind of a backend exception: its ``fault_kind`` (e.g. ``hardware_fault``: the
    hardware backend's safety stop), else ``backend_error``."""
    return str(getattr(exc, "fault_kind", "backend_error"))


def _describe(exc: BaseException) -> str:
    text = " ".join(str(exc).split())
    return f"{type(exc).__name__}: {text}" if text else type(exc).__name__


@dataclass
class RunRecord:
    """Everything a run produced, one entry per period (approach and tracking)."""

    duration: float
    """Desired execution time T [s]."""
    dt: float
    """Control period Δt [s]."""
    steps: list[dict[str, Any]] = field(default_factory=list)
    """Per-step records (see ``VECTOR_KEYS`` and ``loop.py``'s ``_record``)."""
    events: list[dict[str, Any]] = field(default_factory=list)
    """Phase changes, rejected commands, the safety cap, the end of the run."""
    completed: bool = False
    """Whether the path time reached T before the safety cap."""
    t_act: float | None = None
    """Actual execution time T_act [s] (None if not completed)."""
    stop_reason: str = ""
    """Why the run ended, in words."""
    wall_time: float = float("nan")
    """Wall-clock duration of the loop [s]."""
    start_utc_ns: int | None = None
    """Wall-clock (UTC) time the loop started [ns since the epoch]; the run log's time
    origin (None: a hand-made record, the log starts at 0)."""
    start_residual: float | None = None
    """``on_path`` paths: |P̃(θ_start) − P_d(0)| of the start posture [m] (None from home)."""
    fault: dict[str, Any] | None = None
    """The fault that stopped the run: ``kind``, ``step``, ``time`` [s], ``message``
    (None: no fault stopped it)."""
    fault_streak: int = 0
    """Faulty steps in a row so far (see ``MAX_FAULT_STEPS``)."""
    last_faulty_step: int = -1
    """The step last counted as faulty (a step counts once, whatever went wrong)."""

    def faulty_step(self, kind: str, step: int, time_s: float, message: str, log: bool) -> None:
        """Count a faulty step (logging it if ``log``); raises ``RunFault`` once
        ``MAX_FAULT_STEPS`` came in a row."""
        if step != self.last_faulty_step:
            self.fault_streak += 1
            self.last_faulty_step = step
        if log:
            self.event(FAULT_EVENT, step, time_s, f"{kind}: {message}")
        if self.fault_streak >= MAX_FAULT_STEPS:
            raise RunFault(kind, f"{MAX_FAULT_STEPS} faulty steps in a row ({kind}: {message})")

    def column(self, key: str, phase: str | None = "track") -> np.ndarray:
        """One field over the steps of ``phase`` (None: all): (M,) or (M, k)."""
        rows = [s[key] for s in self.steps if phase is None or s["phase"] == phase]
        return np.asarray(rows)

    def event(self, kind: str, step: int, time_s: float, message: str) -> None:
        self.events.append({"kind": kind, "step": step, "time": time_s, "message": message})


def _backend_step(backend: Backend, command: np.ndarray, dt: float) -> Observation:
    """``backend.step``; any exception but ``CommandRejected`` is a ``backend_error``."""
    try:
        return backend.step(command, dt)
    except CommandRejected:
        raise
    except Exception as exc:
        raise RunFault(_backend_kind(exc), f"the backend raised {_describe(exc)}") from exc


def _apply(
    backend: Backend,
    command: np.ndarray,
    previous: np.ndarray,
    dt: float,
    record: RunRecord,
    step: int,
) -> tuple[Observation, np.ndarray, bool]:
    """Step the backend; on ``CommandRejected`` log it and hold ``previous`` (a faulty
    step); a non-finite ``command`` is not sent, ``previous`` is held instead."""
    command = np.asarray(command, float)
    if not np.all(np.isfinite(command)):
        record.faulty_step(
            "nonfinite_command",
            step,
            backend.time,
            "non-finite motor command, holding the previous one",
            log=True,
        )
        return _backend_step(backend, previous, dt), previous, False
    try:
        obs = _backend_step(backend, command, dt)
    except CommandRejected as exc:
        record.event(
            "command_rejected",
            step,
            backend.time,
            f"backend rejected the command, holding the previous one: {exc}",
        )
        try:
            obs = _backend_step(backend, previous, dt)
        except CommandRejected as again:
            raise RunFault(
                "command_rejected", f"the backend rejected the held command too: {again}"
            ) from again
        record.faulty_step("command_rejected", step, backend.time, str(exc), log=False)
        return obs, previous, False
    return obs, command.copy(), True


def _decision_fields(d: ControlDecision | None, phase: str, n: int) -> dict[str, Any]:
    """The controller's part of a step record (NaN / empty during the approach)."""
    nan3, nan_n = np.full(3, np.nan), np.full(n, np.nan)
    if d is None:
        return {
            "target": nan3,
            "plan_tip": nan3,
            "plan_sigma": nan3,
            "plan_tau": nan_n,
            "plan_sigma_tau": nan_n,
            "slack": nan_n,
            "disturbance": nan3,
            "source": phase,
            "clamped": False,
            "reason": "",
            "primary_status": "",
            "primary_detail": "",
            "primary_time": math.nan,
            "primary_iterations": 0,
            "primary_violation": math.nan,
            "primary_kkt": math.nan,
            "secondary_status": "",
            "secondary_detail": "",
            "secondary_time": math.nan,
            "secondary_iterations": 0,
            "secondary_violation": math.nan,
            "secondary_kkt": math.nan,
            "tip_deviation": math.nan,
            "step_time": math.nan,
        }

    def vec(value: np.ndarray | None, empty: np.ndarray) -> np.ndarray:
        return empty if value is None else np.asarray(value, float)

    return {
        "target": vec(d.reference, nan3),
        "plan_tip": vec(d.tip_pred, nan3),
        "plan_sigma": vec(d.tip_std, nan3),
        "plan_tau": vec(d.torque_pred, nan_n),
        "plan_sigma_tau": vec(d.torque_std, nan_n),
        "slack": vec(d.slack, nan_n),
        "disturbance": vec(d.disturbance, nan3),
        "source": d.source,
        "clamped": bool(d.clamped),
        "reason": d.reason,
        "primary_status": "" if d.primary_status is None else str(d.primary_status),
        "primary_detail": d.primary_detail,
        "primary_time": d.primary_time,
        "primary_iterations": d.primary_iterations,
        "primary_violation": d.primary_violation,
        "primary_kkt": d.primary_kkt,
        "secondary_status": "" if d.secondary_status is None else str(d.secondary_status),
        "secondary_detail": d.secondary_detail,
        "secondary_time": d.secondary_time,
        "secondary_iterations": d.secondary_iterations,
        "secondary_violation": d.secondary_violation,
        "secondary_kkt": d.secondary_kkt,
        "tip_deviation": d.tip_deviation,
        "step_time": d.step_time,
    }


def _record(
    record: RunRecord,
    models: ControlModels,
    step: int,
    phase: str,
    t: float,
    obs: Observation,
    reference: np.ndarray,
    path_time: float,
    s: float,
    command: np.ndarray,
    velocity_cmd: np.ndarray,
    accepted: bool,
    decision: ControlDecision | None,
) -> None:
    """Append one step: the observation at the end of the period, the reference at the
    advanced path time, the BNN predictions at the measured state, the decision."""
    try:
        tip, var = models.tip_numeric(obs.theta)
        tau_pred, sigma_tau = models.torque_numeric(obs.theta, obs.theta_dot)
    except Exception as exc:
        raise RunFault(
            "model_error", f"the models raised {_describe(exc)} at the measured state"
        ) from exc
    row: dict[str, Any] = {
        "step": step,
        "phase": phase,
        "time": float(obs.time),
        "t": t,
        "path_time": path_time,
        "s": s,
        "rejected": not accepted,
        "reference": np.asarray(reference, float),
        "tip_true": obs.tip_true,
        "tip": obs.tip,
        "pred_tip": tip,
        "pred_sigma": np.sqrt(np.maximum(var, 0.0)),
        "theta": obs.theta,
        "theta_dot": obs.theta_dot,
        "theta_cmd": command,
        "theta_dot_cmd": velocity_cmd,
        "tau_true": obs.tau_true,
        "tau": obs.tau,
        "tau_pred": tau_pred,
        "sigma_tau": sigma_tau,
    }
    row.update(_decision_fields(decision, phase, models.n))
    record.steps.append(row)
    values = (tip, var, tau_pred, sigma_tau)
    if not all(np.all(np.isfinite(np.asarray(v, float))) for v in values):
        record.faulty_step(
            "nonfinite_model",
            step,
            float(obs.time),
            "the models returned non-finite values at the measured state",
            log=record.fault_streak == 0,
        )
    elif accepted:
        record.fault_streak = 0


def _progress(console: Console | None) -> Progress:
    return Progress(
        TextColumn("[bold]track[/] {task.description}"),
        BarColumn(),
        TextColumn("τ {task.completed:.1f}/{task.total:.0f} s"),
        TextColumn("t {task.fields[t]:.1f} s"),
        TimeElapsedColumn(),
        console=console,
        transient=False,
    )


def run_track_loop(
    backend: Backend,
    controller: Controller,
    models: ControlModels,
    path: ReferencePath,
    theta_start: np.ndarray,
    settings: TrackSettings,
    console: Console | None = None,
    positioned: bool = False,
) -> RunRecord:
    """Approach (to ``theta_start``: the start posture of an ``on_path`` path, the home
    posture of the others, or with ``positioned`` the data-family posture of P_d(0) a
    home-started path is positioned at, ``run.home_branch``) and track ``path`` until
    τ = T, the safety cap or a fault (module docstring, point 5)."""
    dt = float(controller.dt)
    record = RunRecord(duration=path.duration, dt=dt, start_utc_ns=time.time_ns())
    start_wall = time.perf_counter()
    try:
        with _blas_threads(settings.blas_threads):
            _run(
                record,
                backend,
                controller,
                models,
                path,
                theta_start,
                settings,
                console,
                positioned,
            )
    except RunFault as fault:
        time_s = float(getattr(backend, "time", math.nan))
        step = len(record.steps)
        record.completed, record.t_act = False, None
        record.fault = {"kind": fault.kind, "step": step, "time": time_s, "message": fault.message}
        record.stop_reason = f"stopped by a fault at step {step}: {fault.message}"
        record.event(FAULT_EVENT, step, time_s, f"{fault.kind}: {record.stop_reason}")
    record.wall_time = time.perf_counter() - start_wall
    return record


def _blas_threads(n: int) -> contextlib.AbstractContextManager:
    """numpy's BLAS limited to ``n`` threads inside the block (0: unchanged)."""
    if n < 0:
        raise ValueError(f"run.blas_threads must be >= 0, got {n}")
    return threadpool_limits(limits=n, user_api="blas") if n else contextlib.nullcontext()


def _run(
    record: RunRecord,
    backend: Backend,
    controller: Controller,
    models: ControlModels,
    path: ReferencePath,
    theta_start: np.ndarray,
    settings: TrackSettings,
    console: Console | None,
    positioned: bool = False,
) -> None:
    """The loop of ``run_track_loop``, filling ``record``; raises ``RunFault``."""
    dt = record.dt
    try:
        obs = backend.reset()
    except Exception as exc:
        raise RunFault(_backend_kind(exc), f"the backend raised {_describe(exc)} on reset") from exc
    command = np.asarray(obs.theta, float).copy()
    step = 0
    on_path = path.cfg.start == "on_path"
    if on_path or np.any(np.asarray(theta_start, float) != 0.0):
        first = path.position(0.0)
        if on_path:
            record.event("phase", step, obs.time, "approach: home to the first point of the path")
            record.start_residual = float(
                np.linalg.norm(models.tip_numeric(np.asarray(theta_start, float))[0] - first)
            )
            record.event(
                "start",
                step,
                obs.time,
                "start posture: BNN-corrected tip "
                f"{record.start_residual * 1e3:.4g} mm from the first point of "
                "the path",
            )
        elif positioned:
            record.event(
                "phase",
                step,
                obs.time,
                "approach: home to the data-family "
                "posture of the first point, θ = "
                + ", ".join(f"{v:.3g}" for v in theta_start)
                + " rad",
            )
        else:
            record.event(
                "phase",
                step,
                obs.time,
                "approach: the straight tool rolled to "
                "θ = " + ", ".join(f"{v:.3g}" for v in theta_start) + " rad",
            )
        plan = approach_commands(
            obs.theta, theta_start, dt, models.bounds.velocity, settings.approach_speed
        )
        t_end = len(plan) * dt
        for c in plan:
            previous = command
            obs, command, ok = _apply(backend, c, previous, dt, record, step)
            _record(
                record,
                models,
                step,
                "approach",
                obs.time - t_end,
                obs,
                first,
                0.0,
                0.0,
                command,
                (command - previous) / dt,
                ok,
                None,
            )
            step += 1
    t0 = obs.time
    record.event("phase", step, obs.time, "tracking")
    controller.reset()
    progress = PathProgress(path)
    max_steps = max(1, math.ceil(settings.max_time_factor * path.duration / dt - 1e-9))
    with _progress(console) as bar:
        task = bar.add_task(path.cfg.shape, total=path.duration, t=0.0)
        for _ in range(max_steps):
            state = ControlState.from_observation(obs, command)
            try:
                decision = controller.step(state, progress)
            except Exception as exc:
                raise RunFault(
                    "controller_error", f"the controller raised {_describe(exc)}"
                ) from exc
            previous = command
            obs, command, ok = _apply(backend, decision.theta_cmd, previous, dt, record, step)
            s = float(decision.s)
            if not math.isfinite(s):
                record.faulty_step(
                    "nonfinite_command",
                    step,
                    obs.time,
                    f"non-finite scaling s = {s}, the path time holds",
                    log=True,
                )
                s = 0.0
            elif not np.all(np.isfinite(np.asarray(decision.theta_cmd, float))):
                s = 0.0  # the command was not sent: the path time holds too
            progress.advance(s, dt)
            _record(
                record,
                models,
                step,
                "track",
                round(obs.time - t0, 9),
                obs,
                path.position(progress.tau),
                progress.tau,
                s,
                command,
                (command - previous) / dt,
                ok,
                decision,
            )
            step += 1
            bar.update(task, completed=progress.tau, t=progress.time)
            if progress.finished:
                break
    if progress.finished:
        record.completed, record.t_act = True, round(float(progress.t_act), 9)
        record.stop_reason = (
            f"path time reached T = {path.duration:g} s at t = {progress.t_act:.1f} s"
        )
        record.event("finished", step, obs.time, record.stop_reason)
    else:
        record.stop_reason = (
            f"stopped at the safety cap t = {progress.time:.1f} s ({settings.max_time_factor:g}"
            f" T) with the path time at τ = {progress.tau:.1f} of {path.duration:g} s: the "
            "scaling factor held the robot back (bounds too tight, or the path leaves the "
            "reachable workspace)"
        )
        record.event("safety_cap", step, obs.time, record.stop_reason)
