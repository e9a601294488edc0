"""Foxglove well-known messages of a tracking run, JSON-encoded (the run log's 3D channels).

Foxglove recognises a channel by its schema name (``foxglove.FrameTransforms``,
``foxglove.SceneUpdate``, ``foxglove.Log``) whatever the encoding; with ``json`` messages
the schema data is a JSON schema. The schemas here list the fields this module writes
(a subset of Foxglove's own schemas, same names and types).

* ``/tf``: one ``foxglove.FrameTransform`` per link, ``base`` → every joint frame (named
  by ``robot.joint_names``, the modified-DH frames of ``robot/kinematics.py``) → ``tip``,
  from the true kinematics at the measured θ;
* ``/scene``: the tool as a line through the frame origins, the σ_P ellipsoid (a sphere of
  diameter 2σ_P per axis) at the BNN's predicted tip, and one segment of the true tip's
  trail per step (each with its own id, so the trail accumulates during playback; a
  viewer that clears its scene on a seek restarts it there);
* ``/scene/reference``: the reference path as a line strip, written once at the first step;
* ``/log``: the run's events as ``foxglove.Log`` (fault: ERROR; rejected command and
  safety cap: WARNING; else INFO).

All positions are in the ``base`` frame [m].
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from himpc_cli.control.paths import ReferencePath
from himpc_cli.robot.model import RobotModel

BASE, TIP = "base", "tip"
TF, SCENE, SCENE_REFERENCE, LOG = "/tf", "/scene", "/scene/reference", "/log"
LOG_NAME = "himpc.track"
LOG_LEVELS = {"fault": 4, "command_rejected": 3, "safety_cap": 3}
"""foxglove.LogLevel of an event kind (others: INFO = 2)."""
INFO = 2
TOOL_COLOR = {"r": 0.85, "g": 0.85, "b": 0.9, "a": 1.0}
TRAIL_COLOR = {
    "track": {"r": 0.1, "g": 0.45, "b": 0.95, "a": 1.0},
    "approach": {"r": 0.6, "g": 0.6, "b": 0.6, "a": 1.0},
}
REFERENCE_COLOR = {"r": 0.1, "g": 0.7, "b": 0.2, "a": 1.0}
SIGMA_COLOR = {"r": 1.0, "g": 0.55, "b": 0.0, "a": 0.35}
TOOL_THICKNESS = 1.0e-3
"""World-space line widths [m] (the tool is a few centimetres long)."""
TRAIL_THICKNESS = 3.0e-4
LINE_STRIP = 0

_NUM = {"type": "number"}
_INT = {"type": "integer"}
_STR = {"type": "string"}
_TIME = {"type": "object", "title": "time", "properties": {"sec": _INT, "nsec": _INT}}
_VEC = {"type": "object", "properties": {a: _NUM for a in "xyz"}}
_QUAT = {"type": "object", "properties": {a: _NUM for a in "xyzw"}}
_COLOR = {"type": "object", "properties": {a: _NUM for a in "rgba"}}
_POSE = {"type": "object", "properties": {"position": _VEC, "orientation": _QUAT}}


def _obj(title: str, props: dict[str, Any]) -> dict[str, Any]:
    return {"title": title, "type": "object", "properties": props}


def _array_of(item: dict[str, Any]) -> dict[str, Any]:
    return {"type": "array", "items": item}


_TRANSFORM = _obj(
    "foxglove.FrameTransform",
    {
        "timestamp": _TIME,
        "parent_frame_id": _STR,
        "child_frame_id": _STR,
        "translation": _VEC,
        "rotation": _QUAT,
    },
)
_SPHERE = _obj("foxglove.SpherePrimitive", {"pose": _POSE, "size": _VEC, "color": _COLOR})
_LINE = _obj(
    "foxglove.LinePrimitive",
    {
        "type": _INT,
        "pose": _POSE,
        "thickness": _NUM,
        "scale_invariant": {"type": "boolean"},
        "points": _array_of(_VEC),
        "color": _COLOR,
    },
)
_ENTITY = _obj(
    "foxglove.SceneEntity",
    {
        "timestamp": _TIME,
        "frame_id": _STR,
        "id": _STR,
        "lifetime": _TIME,
        "frame_locked": {"type": "boolean"},
        "spheres": _array_of(_SPHERE),
        "lines": _array_of(_LINE),
    },
)
SCHEMAS: dict[str, dict[str, Any]] = {
    "foxglove.FrameTransforms": _obj(
        "foxglove.FrameTransforms", {"transforms": _array_of(_TRANSFORM)}
    ),
    "foxglove.SceneUpdate": _obj(
        "foxglove.SceneUpdate",
        {
            "deletions": _array_of(
                _obj("foxglove.SceneEntityDeletion", {"timestamp": _TIME, "type": _INT, "id": _STR})
            ),
            "entities": _array_of(_ENTITY),
        },
    ),
    "foxglove.Log": _obj(
        "foxglove.Log",
        {
            "timestamp": _TIME,
            "level": _INT,
            "message": _STR,
            "name": _STR,
            "file": _STR,
            "line": _INT,
        },
    ),
}
"""JSON schemas by Foxglove schema name."""
CHANNEL_SCHEMAS = {
    TF: "foxglove.FrameTransforms",
    SCENE: "foxglove.SceneUpdate",
    SCENE_REFERENCE: "foxglove.SceneUpdate",
    LOG: "foxglove.Log",
}
"""The Foxglove channels of a run log and their schema names."""
_IDENTITY = {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}


def stamp(ns: int) -> dict[str, int]:
    """A foxglove ``time`` from nanoseconds."""
    return {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000}


def quaternion(rot: np.ndarray) -> dict[str, float]:
    """The unit quaternion (x, y, z, w) of the rotation matrix ``rot`` (3, 3), w ≥ 0."""
    m = np.asarray(rot, float)
    trace = m[0, 0] + m[1, 1] + m[2, 2]
    if trace > 0.0:
        s = 2.0 * math.sqrt(1.0 + trace)
        q = [(m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s, s / 4]
    else:  # the largest diagonal element keeps the square root away from 0
        i = int(np.argmax(np.diag(m)))
        j, k = (i + 1) % 3, (i + 2) % 3
        s = 2.0 * math.sqrt(max(1.0 + m[i, i] - m[j, j] - m[k, k], 0.0))
        q = [0.0, 0.0, 0.0, (m[k, j] - m[j, k]) / s]
        q[i], q[j], q[k] = s / 4, (m[j, i] + m[i, j]) / s, (m[k, i] + m[i, k]) / s
    q = np.asarray(q) / np.linalg.norm(q)
    q = -q if q[3] < 0.0 else q
    return dict(zip("xyzw", (float(v) for v in q), strict=True))


def frame_names(robot: RobotModel) -> list[str]:
    """The frames of ``/tf`` in chain order: ``base``, the joint frames, ``tip``."""
    return [BASE, *robot.cfg.joint_names, TIP]


def link_frames(robot: RobotModel, theta: np.ndarray) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """Rotations (3, 3) and origins (3,) in the base frame of every frame of
    ``frame_names`` (the tip frame has the last joint's orientation) at motor θ, from the
    true kinematics."""
    rotations, origins, tip = robot.true.joint_frames(np.asarray(theta, float).reshape(-1, 1))
    rots = [np.eye(3), *[np.asarray(r, float) for r in rotations], np.asarray(rotations[-1])]
    pos = [
        np.zeros(3),
        *[np.asarray(o, float).ravel() for o in origins],
        np.asarray(tip, float).ravel(),
    ]
    return rots, pos


def _vec(v: np.ndarray) -> dict[str, float]:
    return {a: float(x) for a, x in zip("xyz", v, strict=True)}


def frame_transforms(robot: RobotModel, theta: np.ndarray, ns: int) -> dict[str, Any]:
    """The ``foxglove.FrameTransforms`` message of one step: each frame in its parent."""
    names = frame_names(robot)
    rots, pos = link_frames(robot, theta)
    transforms = []
    for k in range(1, len(names)):
        parent_rot = rots[k - 1]
        transforms.append(
            {
                "timestamp": stamp(ns),
                "parent_frame_id": names[k - 1],
                "child_frame_id": names[k],
                "translation": _vec(parent_rot.T @ (pos[k] - pos[k - 1])),
                "rotation": quaternion(parent_rot.T @ rots[k]),
            }
        )
    return {"transforms": transforms}


def _line(points: np.ndarray, color: dict[str, float], thickness: float) -> dict[str, Any]:
    return {
        "type": LINE_STRIP,
        "pose": {"position": _vec(np.zeros(3)), "orientation": _IDENTITY},
        "thickness": thickness,
        "scale_invariant": False,
        "points": [_vec(p) for p in points],
        "color": color,
    }


def _entity(entity_id: str, ns: int, **primitives: list[dict[str, Any]]) -> dict[str, Any]:
    return {
        "timestamp": stamp(ns),
        "frame_id": BASE,
        "id": entity_id,
        "lifetime": {"sec": 0, "nsec": 0},
        "frame_locked": False,
        **primitives,
    }


def scene_update(
    robot: RobotModel, row: dict[str, Any], previous_tip: np.ndarray | None, ns: int
) -> dict[str, Any]:
    """The ``/scene`` message of one step record: the tool, the σ_P ellipsoid at the
    predicted tip (left out while not finite) and the trail segment from
    ``previous_tip`` to this step's true tip."""
    _, pos = link_frames(robot, row["theta"])
    entities = [_entity("tool", ns, lines=[_line(np.array(pos), TOOL_COLOR, TOOL_THICKNESS)])]
    centre = np.asarray(row["pred_tip"], float).ravel()
    sigma = np.asarray(row["pred_sigma"], float).ravel()
    if np.all(np.isfinite(centre)) and np.all(np.isfinite(sigma)):
        entities.append(
            _entity(
                "sigma_P",
                ns,
                spheres=[
                    {
                        "pose": {"position": _vec(centre), "orientation": _IDENTITY},
                        "size": _vec(2.0 * sigma),
                        "color": SIGMA_COLOR,
                    }
                ],
            )
        )
    tip = np.asarray(row["tip_true"], float).ravel()
    if previous_tip is not None and np.all(np.isfinite(tip)) and np.all(np.isfinite(previous_tip)):
        color = TRAIL_COLOR.get(str(row["phase"]), TRAIL_COLOR["track"])
        entities.append(
            _entity(
                f"trail/{int(row['step'])}",
                ns,
                lines=[_line(np.array([previous_tip, tip]), color, TRAIL_THICKNESS)],
            )
        )
    return {"deletions": [], "entities": entities}


def path_polyline(path: ReferencePath, n: int = 400) -> np.ndarray:
    """P_d(τ) at ``n`` path times over [0, T] and at the path's corners [m], shape (M, 3)."""
    taus = np.union1d(np.linspace(0.0, path.duration, n), path.key_times)
    return np.asarray(path.position(taus), float).reshape(-1, 3)


def reference_scene(points: np.ndarray, ns: int) -> dict[str, Any]:
    """The ``/scene/reference`` message: the reference path as one line strip."""
    return {
        "deletions": [],
        "entities": [
            _entity("reference", ns, lines=[_line(points, REFERENCE_COLOR, TRAIL_THICKNESS)])
        ],
    }


def log_message(event: dict[str, Any], ns: int) -> dict[str, Any]:
    """The ``foxglove.Log`` message of a run event."""
    kind = str(event["kind"])
    return {
        "timestamp": stamp(ns),
        "level": LOG_LEVELS.get(kind, INFO),
        "message": f"{kind}: {event['message']}",
        "name": LOG_NAME,
        "file": "",
        "line": 0,
    }
