"""The closed loop of a tracking run at the controller's period Δt.

1. ``backend.reset()``: the robot at rest in the straight home configuration θ = 0.
2. Approach (paths with ``start: on_path`` only): motor commands from home to the start
   posture ``theta_start`` (``setup.start_posture``: the BNN-corrected tip on P_d(0), in
   the posture family of the data; its residual |P̃(θ_start) − P_d(0)| is logged as the
   ``start`` event and ``RunRecord.start_residual``) with a quintic law at a fraction of
   the velocity bounds (``approach_commands``); logged with phase ``approach``, excluded
   from every metric. Paths with ``start: home`` skip it: the initial positioning is part
   of the run (the metrics window excludes it, see ``metrics.py``).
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

Each step is recorded AFTER the period: the observation at its end and the reference at
the advanced path time P_d(τ_{j+1}), the point the step's command was aiming for.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from rich.console import Console
from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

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

VECTOR_KEYS = ("reference", "target", "tip_true", "tip", "pred_tip", "pred_sigma", "plan_tip",
               "plan_sigma", "theta", "theta_dot", "theta_cmd", "theta_dot_cmd", "tau_true",
               "tau", "tau_pred", "sigma_tau", "plan_tau", "plan_sigma_tau", "slack",
               "disturbance")
"""Per-step vectors of a ``RunRecord`` (3 for tip quantities, n for motor quantities)."""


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
    start_residual: float | None = None
    """``on_path`` paths: |P̃(θ_start) − P_d(0)| of the start posture [m] (None from home)."""

    def column(self, key: str, phase: str | None = "track") -> np.ndarray:
        """One field over the steps of ``phase`` (None: all): (M,) or (M, k)."""
        rows = [s[key] for s in self.steps if phase is None or s["phase"] == phase]
        return np.asarray(rows)

    def event(self, kind: str, step: int, time_s: float, message: str) -> None:
        self.events.append({"kind": kind, "step": step, "time": time_s, "message": message})


def _apply(backend: Backend, command: np.ndarray, previous: np.ndarray, dt: float,
           record: RunRecord, step: int) -> tuple[Observation, np.ndarray, bool]:
    """Step the backend; on ``CommandRejected`` log it and hold ``previous``."""
    try:
        return backend.step(command, dt), np.asarray(command, float).copy(), True
    except CommandRejected as exc:
        record.event("command_rejected", step, backend.time,
                     f"backend rejected the command, holding the previous one: {exc}")
        return backend.step(previous, dt), previous, False


def _decision_fields(d: ControlDecision | None, phase: str, n: int) -> dict[str, Any]:
    """The controller's part of a step record (NaN / empty during the approach)."""
    nan3, nan_n = np.full(3, np.nan), np.full(n, np.nan)
    if d is None:
        return {"target": nan3, "plan_tip": nan3, "plan_sigma": nan3, "plan_tau": nan_n,
                "plan_sigma_tau": nan_n, "slack": nan_n, "disturbance": nan3,
                "source": phase, "clamped": False, "reason": "",
                "primary_status": "", "primary_time": math.nan, "primary_iterations": 0,
                "primary_violation": math.nan, "primary_kkt": math.nan,
                "secondary_status": "", "secondary_time": math.nan, "secondary_iterations": 0,
                "secondary_violation": math.nan, "secondary_kkt": math.nan,
                "tip_deviation": math.nan, "step_time": math.nan}

    def vec(value: np.ndarray | None, empty: np.ndarray) -> np.ndarray:
        return empty if value is None else np.asarray(value, float)

    return {"target": vec(d.reference, nan3), "plan_tip": vec(d.tip_pred, nan3),
            "plan_sigma": vec(d.tip_std, nan3), "plan_tau": vec(d.torque_pred, nan_n),
            "plan_sigma_tau": vec(d.torque_std, nan_n), "slack": vec(d.slack, nan_n),
            "disturbance": vec(d.disturbance, nan3),
            "source": d.source, "clamped": bool(d.clamped), "reason": d.reason,
            "primary_status": d.primary_status, "primary_time": d.primary_time,
            "primary_iterations": d.primary_iterations,
            "primary_violation": d.primary_violation, "primary_kkt": d.primary_kkt,
            "secondary_status": d.secondary_status, "secondary_time": d.secondary_time,
            "secondary_iterations": d.secondary_iterations,
            "secondary_violation": d.secondary_violation, "secondary_kkt": d.secondary_kkt,
            "tip_deviation": d.tip_deviation, "step_time": d.step_time}


def _record(record: RunRecord, models: ControlModels, step: int, phase: str, t: float,
            obs: Observation, reference: np.ndarray, path_time: float, s: float,
            command: np.ndarray, velocity_cmd: np.ndarray, accepted: bool,
            decision: ControlDecision | None) -> None:
    """Append one step: the observation at the end of the period, the reference at the
    advanced path time, the BNN predictions at the measured state, the decision."""
    tip, var = models.tip_numeric(obs.theta)
    tau_pred, sigma_tau = models.torque_numeric(obs.theta, obs.theta_dot)
    row: dict[str, Any] = {
        "step": step, "phase": phase, "time": float(obs.time), "t": t, "path_time": path_time,
        "s": s, "rejected": not accepted, "reference": np.asarray(reference, float),
        "tip_true": obs.tip_true, "tip": obs.tip, "pred_tip": tip,
        "pred_sigma": np.sqrt(np.maximum(var, 0.0)), "theta": obs.theta,
        "theta_dot": obs.theta_dot, "theta_cmd": command, "theta_dot_cmd": velocity_cmd,
        "tau_true": obs.tau_true, "tau": obs.tau, "tau_pred": tau_pred, "sigma_tau": sigma_tau,
    }
    row.update(_decision_fields(decision, phase, models.n))
    record.steps.append(row)


def _progress(console: Console | None) -> Progress:
    return Progress(TextColumn("[bold]track[/] {task.description}"), BarColumn(),
                    TextColumn("τ {task.completed:.1f}/{task.total:.0f} s"),
                    TextColumn("t {task.fields[t]:.1f} s"), TimeElapsedColumn(),
                    console=console, transient=False)


def run_track_loop(backend: Backend, controller: Controller, models: ControlModels,
                   path: ReferencePath, theta_start: np.ndarray, settings: TrackSettings,
                   console: Console | None = None) -> RunRecord:
    """Approach (``on_path`` paths) and track ``path`` until τ = T or the safety cap."""
    dt = float(controller.dt)
    record = RunRecord(duration=path.duration, dt=dt)
    start_wall = time.perf_counter()
    obs = backend.reset()
    command = np.asarray(obs.theta, float).copy()
    step = 0
    if path.cfg.start == "on_path":
        record.event("phase", step, obs.time, "approach: home to the first point of the path")
        first = path.position(0.0)
        record.start_residual = float(np.linalg.norm(
            models.tip_numeric(np.asarray(theta_start, float))[0] - first))
        record.event("start", step, obs.time, "start posture: BNN-corrected tip "
                     f"{record.start_residual * 1e3:.4g} mm from the first point of the path")
        plan = approach_commands(obs.theta, theta_start, dt, models.bounds.velocity,
                                 settings.approach_speed)
        t_end = len(plan) * dt
        for c in plan:
            previous = command
            obs, command, ok = _apply(backend, c, previous, dt, record, step)
            _record(record, models, step, "approach", obs.time - t_end, obs, first, 0.0, 0.0,
                    command, (command - previous) / dt, ok, None)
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
            decision = controller.step(state, progress)
            previous = command
            obs, command, ok = _apply(backend, decision.theta_cmd, previous, dt, record, step)
            s = decision.s
            progress.advance(s, dt)
            _record(record, models, step, "track", round(obs.time - t0, 9), obs,
                    path.position(progress.tau), progress.tau, s, command,
                    (command - previous) / dt, ok, decision)
            step += 1
            bar.update(task, completed=progress.tau, t=progress.time)
            if progress.finished:
                break
    record.wall_time = time.perf_counter() - start_wall
    if progress.finished:
        record.completed, record.t_act = True, round(float(progress.t_act), 9)
        record.stop_reason = f"path time reached T = {path.duration:g} s at t = " \
                             f"{progress.t_act:.1f} s"
        record.event("finished", step, obs.time, record.stop_reason)
    else:
        record.stop_reason = (
            f"stopped at the safety cap t = {progress.time:.1f} s ({settings.max_time_factor:g}"
            f" T) with the path time at τ = {progress.tau:.1f} of {path.duration:g} s: the "
            "scaling factor held the robot back (bounds too tight, or the path leaves the "
            "reachable workspace)")
        record.event("safety_cap", step, obs.time, record.stop_reason)
    return record
