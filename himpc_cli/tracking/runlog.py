"""The MCAP log of a tracking run: one JSON message per control step on each channel.

``log_time`` = ``publish_time`` = the run's wall-clock start (UTC, ``RunRecord.start_utc_ns``)
+ the backend time of the step, so a viewer shows when the run happened. Channels (JSON
encoding, one JSON schema each; every message carries ``step``, ``phase`` (``approach`` or
``track``) and ``t``, the control time since tracking started [s], negative during the
approach):

* ``/reference``: path time ``path_time`` [s] (also as ``tau``, its older name), applied
  scaling ``s`` [-], desired tip ``reference`` = P_d(τ) [m] and the MPC's first-step
  target ``target`` [m];
* ``/tip``: ``true`` (noiseless) and ``measured`` (noisy) tip [m], ``error`` = true −
  reference [m] and its norm ``error_norm_mm`` [mm];
* ``/prediction``: BNN tip P̃(θ) and ``sigma`` σ_P(θ) at the measured θ [m]; the plan's
  prediction at the commanded θ (``plan_tip``, ``plan_sigma``) [m]; the tip disturbance
  estimate d̂ of tip feedback (``disturbance``, null without it) [m];
* ``/motors``: measured ``theta`` [rad], ``theta_dot`` [rad/s], accepted command
  ``theta_cmd`` [rad] and its velocity ``theta_dot_cmd`` [rad/s], ``rejected`` flag;
* ``/torques``: ``actual`` (noiseless) and ``measured`` torques, BNN ``predicted`` Γ̃ and
  ``sigma`` σ_τ at the measured (θ, θ̇), the plan's values and the slack ρ [N·m];
* ``/mpc``: ``source`` of the applied plan (secondary, primary, shifted_plan, hold, pinv),
  ``clamped``, ``reason`` (why the step holds, else empty), and per MPC ``status`` (a
  ``SolveStatus`` value, empty without a solve), its ``detail`` text, ``solve_time``
  [s], ``iterations``, ``violation`` and ``kkt`` [-]; the task deviation of the
  secondary [m] and the whole step's time [s];
* ``/motor_state``: the values of ``/motors`` and ``/torques`` keyed by motor name, each
  field named with its unit (``theta_rad``, ``theta_dot_rad_s``, ``tau_Nm``, ...; see
  ``MOTOR_FIELDS``);
* ``/events``: ``kind`` (phase, start, command_rejected, safety_cap, finished, fault) and
  ``message`` (a ``fault`` message starts with its kind, e.g. ``controller_error: ...``;
  see ``loop.py``);
* ``/tf``, ``/scene``, ``/scene/reference``, ``/log``: Foxglove's well-known schemas for
  its 3D and log panels (``foxglove.py``).

Vectors of 3 are ``{"x", "y", "z"}`` objects, motor vectors arrays in motor order. NaN
(no value, e.g. no plan during the approach) is written as ``null`` so strict JSON
readers (Foxglove) accept every message. The metadata record ``himpc.run`` holds the run
id, lineage and outcome.
"""

from __future__ import annotations

import io
import json
import math
from typing import Any

import numpy as np
from mcap.writer import Writer

from himpc_cli.robot.model import RobotModel
from himpc_cli.tracking import foxglove
from himpc_cli.tracking.loop import RunRecord

RUN_METADATA = "himpc.run"
NUM = {"type": ["number", "null"]}
POINT = {"type": "object", "properties": {a: NUM for a in "xyz"}}
ARRAY = {"type": "array", "items": NUM}
COMMON = {"step": {"type": "integer"}, "phase": {"type": "string"}, "t": NUM}
CHANNELS: dict[str, dict[str, Any]] = {
    "/reference": {
        "path_time": {**NUM, "description": "path time τ [s]"},
        "tau": {**NUM, "description": "path time τ [s] (older name of path_time)"},
        "s": NUM,
        "reference": POINT,
        "target": POINT,
    },
    "/tip": {"true": POINT, "measured": POINT, "error": POINT, "error_norm_mm": NUM},
    "/prediction": {
        "tip": POINT,
        "sigma": POINT,
        "plan_tip": POINT,
        "plan_sigma": POINT,
        "disturbance": POINT,
    },
    "/motors": {
        "theta": ARRAY,
        "theta_dot": ARRAY,
        "theta_cmd": ARRAY,
        "theta_dot_cmd": ARRAY,
        "rejected": {"type": "boolean"},
    },
    "/torques": {
        "actual": ARRAY,
        "measured": ARRAY,
        "predicted": ARRAY,
        "sigma": ARRAY,
        "plan_predicted": ARRAY,
        "plan_sigma": ARRAY,
        "slack": ARRAY,
    },
    "/mpc": {
        "source": {"type": "string"},
        "clamped": {"type": "boolean"},
        "reason": {"type": "string"},
        "primary": {"type": "object"},
        "secondary": {"type": "object"},
        "tip_deviation": NUM,
        "step_time": NUM,
    },
}
"""Per-step channels and the fields of their messages (besides ``COMMON``)."""
MOTOR_STATE = "/motor_state"
MOTOR_FIELDS = {
    "theta_rad": "theta",
    "theta_dot_rad_s": "theta_dot",
    "theta_cmd_rad": "theta_cmd",
    "theta_dot_cmd_rad_s": "theta_dot_cmd",
    "tau_Nm": "tau_true",
    "tau_measured_Nm": "tau",
    "tau_predicted_Nm": "tau_pred",
    "sigma_tau_Nm": "sigma_tau",
    "plan_tau_Nm": "plan_tau",
    "plan_sigma_tau_Nm": "plan_sigma_tau",
    "slack_Nm": "slack",
}
"""``/motor_state`` fields of each motor (name with unit) and the step record key."""
EVENTS = "/events"
EVENT_FIELDS = {
    "step": {"type": "integer"},
    "time": NUM,
    "kind": {"type": "string"},
    "message": {"type": "string"},
}


def _num(value: Any) -> float | None:
    value = float(value)
    return value if math.isfinite(value) else None


def _point(v: np.ndarray) -> dict[str, float | None]:
    return {a: _num(x) for a, x in zip("xyz", np.asarray(v, float), strict=True)}


def _array(v: np.ndarray) -> list[float | None]:
    return [_num(x) for x in np.asarray(v, float)]


def step_messages(row: dict[str, Any]) -> dict[str, dict[str, Any]]:
    """The messages of one step record, by channel."""
    common = {"step": int(row["step"]), "phase": row["phase"], "t": _num(row["t"])}
    msgs = {
        "/reference": {
            "path_time": _num(row["path_time"]),
            "tau": _num(row["path_time"]),
            "s": _num(row["s"]),
            "reference": _point(row["reference"]),
            "target": _point(row["target"]),
        },
        "/tip": {
            "true": _point(row["tip_true"]),
            "measured": _point(row["tip"]),
            "error": _point(row["tip_true"] - row["reference"]),
            "error_norm_mm": _num(
                1e3 * np.linalg.norm(np.asarray(row["tip_true"], float) - row["reference"])
            ),
        },
        "/prediction": {
            "tip": _point(row["pred_tip"]),
            "sigma": _point(row["pred_sigma"]),
            "plan_tip": _point(row["plan_tip"]),
            "plan_sigma": _point(row["plan_sigma"]),
            "disturbance": _point(row["disturbance"]),
        },
        "/motors": {
            "theta": _array(row["theta"]),
            "theta_dot": _array(row["theta_dot"]),
            "theta_cmd": _array(row["theta_cmd"]),
            "theta_dot_cmd": _array(row["theta_dot_cmd"]),
            "rejected": bool(row["rejected"]),
        },
        "/torques": {
            "actual": _array(row["tau_true"]),
            "measured": _array(row["tau"]),
            "predicted": _array(row["tau_pred"]),
            "sigma": _array(row["sigma_tau"]),
            "plan_predicted": _array(row["plan_tau"]),
            "plan_sigma": _array(row["plan_sigma_tau"]),
            "slack": _array(row["slack"]),
        },
        "/mpc": {
            "source": str(row["source"]),
            "clamped": bool(row["clamped"]),
            "reason": str(row["reason"]),
            "primary": {
                "status": str(row["primary_status"]),
                "detail": str(row.get("primary_detail", "")),
                "solve_time": _num(row["primary_time"]),
                "iterations": int(row["primary_iterations"]),
                "violation": _num(row["primary_violation"]),
                "kkt": _num(row["primary_kkt"]),
            },
            "secondary": {
                "status": str(row["secondary_status"]),
                "detail": str(row.get("secondary_detail", "")),
                "solve_time": _num(row["secondary_time"]),
                "iterations": int(row["secondary_iterations"]),
                "violation": _num(row["secondary_violation"]),
                "kkt": _num(row["secondary_kkt"]),
            },
            "tip_deviation": _num(row["tip_deviation"]),
            "step_time": _num(row["step_time"]),
        },
    }
    return {channel: {**common, **msg} for channel, msg in msgs.items()}


def motor_state(row: dict[str, Any], names: list[str]) -> dict[str, Any]:
    """The ``/motor_state`` message of one step record (motors in ``names`` order)."""
    common = {"step": int(row["step"]), "phase": row["phase"], "t": _num(row["t"])}
    values = {field: np.asarray(row[key], float).ravel() for field, key in MOTOR_FIELDS.items()}
    return {
        **common,
        **{
            name: {field: _num(v[i]) for field, v in values.items()} for i, name in enumerate(names)
        },
    }


def _ns(seconds: float) -> int:
    return max(0, int(round(seconds * 1e9)))


class _Log:
    """An MCAP writer whose messages are JSON, numbered in writing order."""

    def __init__(self, writer: Writer) -> None:
        self.writer = writer
        self.ids: dict[str, int] = {}
        self.sequence = 0

    def channel(self, topic: str, schema_name: str, schema: dict[str, Any]) -> None:
        schema_id = self.writer.register_schema(
            schema_name, "jsonschema", json.dumps(schema, sort_keys=True).encode()
        )
        self.ids[topic] = self.writer.register_channel(topic, "json", schema_id)

    def write(self, topic: str, ns: int, message: dict[str, Any]) -> None:
        self.writer.add_message(
            self.ids[topic],
            log_time=ns,
            publish_time=ns,
            sequence=self.sequence,
            data=json.dumps(message).encode(),
        )


def run_log_mcap(
    record: RunRecord,
    metadata: dict[str, str],
    robot: RobotModel,
    reference_path: np.ndarray | None = None,
) -> bytes:
    """The MCAP bytes of ``record`` (see module docstring); ``metadata`` (str -> str) goes
    into the ``himpc.run`` metadata record; ``robot`` gives the motor and frame names and
    the true kinematics of ``/tf`` and ``/scene``; ``reference_path`` (M, 3) [m] is drawn
    on ``/scene/reference`` (None: the tracking steps' references)."""
    buffer = io.BytesIO()
    writer = Writer(buffer)
    writer.start(profile="", library="himpc")
    log = _Log(writer)
    names = robot.motor_names
    motor_props = {field: NUM for field in MOTOR_FIELDS}
    motor_schema = {
        **COMMON,
        **{name: {"type": "object", "properties": motor_props} for name in names},
    }
    for channel, props in [*CHANNELS.items(), (MOTOR_STATE, motor_schema), (EVENTS, EVENT_FIELDS)]:
        name = channel.strip("/").capitalize()
        fields = props if channel in (EVENTS, MOTOR_STATE) else {**COMMON, **props}
        log.channel(
            channel, f"himpc.run.{name}", {"title": name, "type": "object", "properties": fields}
        )
    for channel, schema_name in foxglove.CHANNEL_SCHEMAS.items():
        log.channel(channel, schema_name, foxglove.SCHEMAS[schema_name])
    origin = record.start_utc_ns or 0
    events = sorted(record.events, key=lambda e: (e["time"], e["step"]))

    def write_event(event: dict[str, Any]) -> None:
        ns = origin + _ns(event["time"])
        log.write(EVENTS, ns, {**event, "time": _num(event["time"])})
        log.write(foxglove.LOG, ns, foxglove.log_message(event, ns))
        log.sequence += 1

    if reference_path is None:
        reference_path = np.array(
            [r["reference"] for r in record.steps if r["phase"] == "track"], float
        ).reshape(-1, 3)
    if record.steps:
        log.write(
            foxglove.SCENE_REFERENCE,
            origin + _ns(record.steps[0]["time"]),
            foxglove.reference_scene(reference_path, origin + _ns(record.steps[0]["time"])),
        )
    previous_tip = None
    for row in record.steps:
        stamp = origin + _ns(row["time"])
        while events and origin + _ns(events[0]["time"]) <= stamp:
            write_event(events.pop(0))
        for channel, msg in step_messages(row).items():
            log.write(channel, stamp, msg)
        log.write(MOTOR_STATE, stamp, motor_state(row, names))
        if np.all(np.isfinite(np.asarray(row["theta"], float))):
            log.write(foxglove.TF, stamp, foxglove.frame_transforms(robot, row["theta"], stamp))
            log.write(foxglove.SCENE, stamp, foxglove.scene_update(robot, row, previous_tip, stamp))
            previous_tip = np.asarray(row["tip_true"], float).ravel()
        log.sequence += 1
    for event in events:
        write_event(event)
    writer.add_metadata(RUN_METADATA, {k: str(v) for k, v in metadata.items()})
    writer.finish()
    return buffer.getvalue()
