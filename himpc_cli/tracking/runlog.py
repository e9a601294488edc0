"""The MCAP log of a tracking run: one JSON message per control step on each channel.

Channels (JSON encoding, one JSON schema each; ``log_time`` = backend time in ns; every
message carries ``step``, ``phase`` (``approach`` or ``track``) and ``t``, the control
time since tracking started [s], negative during the approach):

* ``/reference``: path time ``tau`` [s], applied scaling ``s`` [-], desired tip
  ``reference`` = P_d(τ) [m] and the MPC's first-step target ``target`` [m];
* ``/tip``: ``true`` (noiseless) and ``measured`` (noisy) tip [m], ``error`` = true −
  reference [m];
* ``/prediction``: BNN tip P̃(θ) and ``sigma`` σ_P(θ) at the measured θ [m]; the plan's
  prediction at the commanded θ (``plan_tip``, ``plan_sigma``) [m]; the tip disturbance
  estimate d̂ of tip feedback (``disturbance``, null without it) [m];
* ``/motors``: measured ``theta`` [rad], ``theta_dot`` [rad/s], accepted command
  ``theta_cmd`` [rad] and its velocity ``theta_dot_cmd`` [rad/s], ``rejected`` flag;
* ``/torques``: ``actual`` (noiseless) and ``measured`` torques, BNN ``predicted`` Γ̃ and
  ``sigma`` σ_τ at the measured (θ, θ̇), the plan's values and the slack ρ [N·m];
* ``/mpc``: ``source`` of the applied plan (secondary, primary, shifted_plan, hold, pinv),
  ``clamped``, ``reason`` (why the step holds, else empty), and per MPC ``status``,
  ``solve_time`` [s], ``iterations``, ``violation`` and ``kkt`` [-]; the task deviation
  of the secondary [m] and the whole step's time [s];
* ``/events``: ``kind`` (phase, start, command_rejected, safety_cap, finished, fault) and
  ``message`` (a ``fault`` message starts with its kind, e.g. ``controller_error: ...``;
  see ``loop.py``).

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

from himpc_cli.tracking.loop import RunRecord

RUN_METADATA = "himpc.run"
NUM = {"type": ["number", "null"]}
POINT = {"type": "object", "properties": {a: NUM for a in "xyz"}}
ARRAY = {"type": "array", "items": NUM}
COMMON = {"step": {"type": "integer"}, "phase": {"type": "string"}, "t": NUM}
CHANNELS: dict[str, dict[str, Any]] = {
    "/reference": {"tau": NUM, "s": NUM, "reference": POINT, "target": POINT},
    "/tip": {"true": POINT, "measured": POINT, "error": POINT},
    "/prediction": {"tip": POINT, "sigma": POINT, "plan_tip": POINT, "plan_sigma": POINT,
                    "disturbance": POINT},
    "/motors": {"theta": ARRAY, "theta_dot": ARRAY, "theta_cmd": ARRAY, "theta_dot_cmd": ARRAY,
                "rejected": {"type": "boolean"}},
    "/torques": {"actual": ARRAY, "measured": ARRAY, "predicted": ARRAY, "sigma": ARRAY,
                 "plan_predicted": ARRAY, "plan_sigma": ARRAY, "slack": ARRAY},
    "/mpc": {"source": {"type": "string"}, "clamped": {"type": "boolean"},
             "reason": {"type": "string"}, "primary": {"type": "object"},
             "secondary": {"type": "object"},
             "tip_deviation": NUM, "step_time": NUM},
}
"""Per-step channels and the fields of their messages (besides ``COMMON``)."""
EVENTS = "/events"
EVENT_FIELDS = {"step": {"type": "integer"}, "time": NUM, "kind": {"type": "string"},
                "message": {"type": "string"}}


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
        "/reference": {"tau": _num(row["path_time"]), "s": _num(row["s"]),
                       "reference": _point(row["reference"]), "target": _point(row["target"])},
        "/tip": {"true": _point(row["tip_true"]), "measured": _point(row["tip"]),
                 "error": _point(row["tip_true"] - row["reference"])},
        "/prediction": {"tip": _point(row["pred_tip"]), "sigma": _point(row["pred_sigma"]),
                        "plan_tip": _point(row["plan_tip"]),
                        "plan_sigma": _point(row["plan_sigma"]),
                        "disturbance": _point(row["disturbance"])},
        "/motors": {"theta": _array(row["theta"]), "theta_dot": _array(row["theta_dot"]),
                    "theta_cmd": _array(row["theta_cmd"]),
                    "theta_dot_cmd": _array(row["theta_dot_cmd"]),
                    "rejected": bool(row["rejected"])},
        "/torques": {"actual": _array(row["tau_true"]), "measured": _array(row["tau"]),
                     "predicted": _array(row["tau_pred"]), "sigma": _array(row["sigma_tau"]),
                     "plan_predicted": _array(row["plan_tau"]),
                     "plan_sigma": _array(row["plan_sigma_tau"]), "slack": _array(row["slack"])},
        "/mpc": {"source": str(row["source"]), "clamped": bool(row["clamped"]),
                 "reason": str(row["reason"]),
                 "primary": {"status": str(row["primary_status"]),
                             "solve_time": _num(row["primary_time"]),
                             "iterations": int(row["primary_iterations"]),
                             "violation": _num(row["primary_violation"]),
                             "kkt": _num(row["primary_kkt"])},
                 "secondary": {"status": str(row["secondary_status"]),
                               "solve_time": _num(row["secondary_time"]),
                               "iterations": int(row["secondary_iterations"]),
                               "violation": _num(row["secondary_violation"]),
                               "kkt": _num(row["secondary_kkt"])},
                 "tip_deviation": _num(row["tip_deviation"]), "step_time": _num(row["step_time"])},
    }
    return {channel: {**common, **msg} for channel, msg in msgs.items()}


def _schema(title: str, props: dict[str, Any]) -> bytes:
    return json.dumps({"title": title, "type": "object", "properties": props},
                      sort_keys=True).encode()


def _ns(seconds: float) -> int:
    return max(0, int(round(seconds * 1e9)))


def run_log_mcap(record: RunRecord, metadata: dict[str, str]) -> bytes:
    """The MCAP bytes of ``record`` (see module docstring); ``metadata`` (str -> str) goes
    into the ``himpc.run`` metadata record."""
    buffer = io.BytesIO()
    writer = Writer(buffer)
    writer.start(profile="", library="himpc")
    ids: dict[str, int] = {}
    for channel, props in [*CHANNELS.items(), (EVENTS, EVENT_FIELDS)]:
        name = channel.strip("/").capitalize()
        fields = props if channel == EVENTS else {**COMMON, **props}
        schema = writer.register_schema(f"himpc.run.{name}", "jsonschema", _schema(name, fields))
        ids[channel] = writer.register_channel(channel, "json", schema)
    events = sorted(record.events, key=lambda e: (e["time"], e["step"]))
    sequence = 0
    for row in record.steps:
        stamp = _ns(row["time"])
        while events and _ns(events[0]["time"]) <= stamp:
            event = events.pop(0)
            writer.add_message(ids[EVENTS], log_time=_ns(event["time"]),
                               publish_time=_ns(event["time"]), sequence=sequence,
                               data=json.dumps({**event, "time": _num(event["time"])}).encode())
            sequence += 1
        for channel, msg in step_messages(row).items():
            writer.add_message(ids[channel], log_time=stamp, publish_time=stamp,
                               sequence=sequence, data=json.dumps(msg).encode())
        sequence += 1
    for event in events:
        writer.add_message(ids[EVENTS], log_time=_ns(event["time"]),
                           publish_time=_ns(event["time"]), sequence=sequence,
                           data=json.dumps({**event, "time": _num(event["time"])}).encode())
        sequence += 1
    writer.add_metadata(RUN_METADATA, {k: str(v) for k, v in metadata.items()})
    writer.finish()
    return buffer.getvalue()
