"""The run log's Foxglove channels from a HAND-MADE run record: the well-known schema names
and their JSON encoding, the transform chain base → joints → tip (composed, it gives the
true kinematics' tip), the scene, the log, named motor fields, and log times on the
run's wall clock."""

from __future__ import annotations

import io
import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from mcap.reader import make_reader

from himpc_cli.comparison.runlog import read_track_series
from himpc_cli.control import make_path
from himpc_cli.control.config import PathConfig
from himpc_cli.robot.config import RobotConfig
from himpc_cli.robot.model import RobotModel
from himpc_cli.tracking.foxglove import path_polyline, quaternion
from himpc_cli.tracking.loop import RunRecord
from himpc_cli.tracking.runlog import CHANNELS, EVENTS, MOTOR_STATE, run_log_mcap

START_NS = 1_798_000_000_123_456_789
"""A wall-clock start in December 2026 [ns since the epoch]."""
DT = 0.05
LAYOUT = Path(__file__).resolve().parents[1] / "docs" / "foxglove_layout.json"


@pytest.fixture(scope="module")
def robot() -> RobotModel:
    return RobotModel(RobotConfig())


def _row(robot: RobotModel, i: int, theta: np.ndarray, n_approach: int) -> dict[str, Any]:
    """One step record as ``tracking/loop.py`` writes it, the tip from the true model."""
    n = robot.n_motors
    tip = np.asarray(robot.true.tip_position(theta.reshape(-1, 1))).ravel()
    zero3, zero_n = np.zeros(3), np.zeros(n)
    return {
        "step": i,
        "phase": "approach" if i < n_approach else "track",
        "time": DT * (i + 1),
        "t": DT * (i + 1 - n_approach),
        "path_time": max(0.0, DT * (i + 1 - n_approach)),
        "s": 1.0,
        "rejected": False,
        "reference": tip + 1e-3,
        "tip_true": tip,
        "tip": tip,
        "pred_tip": tip + 2e-4,
        "pred_sigma": np.array([1e-4, 2e-4, 3e-4]),
        "theta": theta,
        "theta_dot": np.full(n, 0.1),
        "theta_cmd": theta,
        "theta_dot_cmd": zero_n,
        "tau_true": np.arange(n, dtype=float),
        "tau": zero_n,
        "tau_pred": zero_n,
        "sigma_tau": np.full(n, 0.1),
        "target": zero3,
        "plan_tip": np.full(3, np.nan),
        "plan_sigma": np.full(3, np.nan),
        "plan_tau": zero_n,
        "plan_sigma_tau": zero_n,
        "slack": zero_n,
        "source": "secondary",
        "clamped": False,
        "reason": "",
        "primary_status": "converged",
        "primary_time": 0.01,
        "primary_iterations": 2,
        "primary_violation": 0.0,
        "primary_kkt": 0.0,
        "secondary_status": "converged",
        "secondary_time": 0.01,
        "secondary_iterations": 1,
        "secondary_violation": 0.0,
        "secondary_kkt": 0.0,
        "disturbance": np.full(3, np.nan),
        "tip_deviation": 0.0,
        "step_time": 0.02,
    }


@pytest.fixture(scope="module")
def run(robot: RobotModel) -> tuple[RunRecord, dict[str, list[tuple[Any, Any, dict]]]]:
    rng = np.random.default_rng(3)
    bounds = robot.position_bounds
    steps = [_row(robot, i, rng.uniform(-0.8, 0.8, robot.n_motors) * bounds, 2) for i in range(8)]
    record = RunRecord(
        duration=0.3,
        dt=DT,
        steps=steps,
        completed=True,
        t_act=0.3,
        stop_reason="test",
        wall_time=1.0,
        start_utc_ns=START_NS,
    )
    record.event("phase", 0, 0.0, "approach")
    record.event("command_rejected", 3, DT * 4, "too fast")
    record.event("finished", 7, DT * 8, "done")
    data = run_log_mcap(record, {"run": "r1"}, robot)
    log: dict[str, list[tuple[Any, Any, dict]]] = {}
    for schema, channel, message in make_reader(io.BytesIO(data)).iter_messages():
        log.setdefault(channel.topic, []).append((schema, channel, message))
    return record, log


def _matrix(q: dict[str, float]) -> np.ndarray:
    x, y, z, w = (q[a] for a in "xyzw")
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def test_foxglove_schemas_are_well_known_and_json(run: tuple) -> None:
    _, log = run
    expected = {
        "/tf": "foxglove.FrameTransforms",
        "/scene": "foxglove.SceneUpdate",
        "/scene/reference": "foxglove.SceneUpdate",
        "/log": "foxglove.Log",
    }
    for topic, name in expected.items():
        schema, channel, message = log[topic][0]
        assert schema.name == name and schema.encoding == "jsonschema", topic
        assert json.loads(schema.data)["title"] == name
        assert channel.message_encoding == "json"
        json.loads(message.data)
    assert set(log) == set(CHANNELS) | {EVENTS, MOTOR_STATE} | set(expected)


def _conforms(value: Any, schema: dict[str, Any], where: str) -> None:
    """``value`` has only fields of ``schema`` (recursively), each of its type; numbers are
    finite (strict JSON readers refuse NaN, Foxglove's schemas have no null)."""
    kind = schema.get("type")
    if "properties" in schema:
        assert isinstance(value, dict), where
        for key, item in value.items():
            assert key in schema["properties"], f"{where}.{key} not in the schema"
            _conforms(item, schema["properties"][key], f"{where}.{key}")
    elif kind == "array":
        assert isinstance(value, list), where
        for i, item in enumerate(value):
            _conforms(item, schema["items"], f"{where}[{i}]")
    elif kind == "number":
        assert isinstance(value, float | int) and not isinstance(value, bool), where
        assert np.isfinite(value), where
    elif kind == "integer":
        assert isinstance(value, int) and not isinstance(value, bool) and value >= 0, where
    elif kind == "string":
        assert isinstance(value, str), where
    elif kind == "boolean":
        assert isinstance(value, bool), where


def test_foxglove_messages_match_their_schemas(run: tuple) -> None:
    _, log = run
    for topic in ("/tf", "/scene", "/scene/reference", "/log"):
        for schema, _, message in log[topic]:
            _conforms(json.loads(message.data), json.loads(schema.data), topic)


def test_transforms_chain_from_base_to_tip_at_the_true_tip(run: tuple, robot: RobotModel) -> None:
    record, log = run
    assert len(log["/tf"]) == len(record.steps)
    for (_, _, message), row in zip(log["/tf"], record.steps, strict=True):
        transforms = json.loads(message.data)["transforms"]
        parent_of = {tf["child_frame_id"]: tf["parent_frame_id"] for tf in transforms}
        assert len(parent_of) == len(transforms) == len(robot.cfg.joint_names) + 1
        frame, chain = "tip", ["tip"]
        while frame in parent_of:
            frame = parent_of[frame]
            chain.append(frame)
        assert chain[-1] == "base" and len(chain) == len(transforms) + 1
        by_child = {tf["child_frame_id"]: tf for tf in transforms}
        rot, pos = np.eye(3), np.zeros(3)
        for child in reversed(chain[:-1]):
            tf = by_child[child]
            pos = pos + rot @ np.array([tf["translation"][a] for a in "xyz"])
            rot = rot @ _matrix(tf["rotation"])
        true_tip = np.asarray(robot.true.tip_position(row["theta"].reshape(-1, 1))).ravel()
        np.testing.assert_allclose(pos, true_tip, rtol=0, atol=1e-9)
        ns = message.log_time
        assert transforms[0]["timestamp"] == {"sec": ns // 10**9, "nsec": ns % 10**9}


def test_log_times_are_the_run_start_plus_the_step_time(run: tuple) -> None:
    record, log = run
    for topic in ("/tip", "/tf", "/scene", MOTOR_STATE):
        times = [m.log_time for _, _, m in log[topic]]
        assert times == [START_NS + round(r["time"] * 1e9) for r in record.steps], topic
        assert [m.publish_time for _, _, m in log[topic]] == times
    ts = [json.loads(m.data)["t"] for _, _, m in log["/tip"]]
    assert ts == pytest.approx([r["t"] for r in record.steps])
    assert [m.log_time for _, _, m in log["/log"]] == [
        START_NS + round(e["time"] * 1e9) for e in record.events
    ]


def test_scene_log_and_named_motors(run: tuple, robot: RobotModel) -> None:
    record, log = run
    assert len(log["/scene/reference"]) == 1
    (entity,) = json.loads(log["/scene/reference"][0][2].data)["entities"]
    assert entity["id"] == "reference" and entity["frame_id"] == "base"
    assert len(entity["lines"][0]["points"]) == 6  # the 6 tracking steps' references
    first, second = (json.loads(m.data)["entities"] for _, _, m in log["/scene"][:2])
    assert {e["id"] for e in first} == {"tool", "sigma_P"}
    assert {e["id"] for e in second} == {"tool", "sigma_P", "trail/1"}
    tool = next(e for e in first if e["id"] == "tool")["lines"][0]["points"]
    assert len(tool) == len(robot.cfg.joint_names) + 2
    np.testing.assert_allclose(
        [tool[-1][a] for a in "xyz"], record.steps[0]["tip_true"], atol=1e-12
    )
    sphere = next(e for e in first if e["id"] == "sigma_P")["spheres"][0]
    np.testing.assert_allclose([sphere["size"][a] for a in "xyz"], [2e-4, 4e-4, 6e-4])
    levels = [json.loads(m.data)["level"] for _, _, m in log["/log"]]
    assert levels == [2, 3, 2]
    assert json.loads(log["/log"][1][2].data)["message"] == "command_rejected: too fast"
    motors = json.loads(log[MOTOR_STATE][0][2].data)
    assert set(robot.motor_names) <= set(motors)
    name = robot.motor_names[1]
    assert motors[name]["theta_rad"] == pytest.approx(record.steps[0]["theta"][1])
    assert motors[name]["tau_Nm"] == pytest.approx(1.0)
    ref = json.loads(log["/reference"][-1][2].data)
    assert ref["path_time"] == ref["tau"] == pytest.approx(record.steps[-1]["path_time"])


def test_project_reader_still_reads_the_log(run: tuple, robot: RobotModel) -> None:
    record, _ = run
    data = run_log_mcap(record, {"run": "r1"}, robot)
    series = read_track_series(data)
    track = [r for r in record.steps if r["phase"] == "track"]
    assert len(series.t) == len(track)
    np.testing.assert_allclose(series.tip, [r["tip_true"] for r in track], atol=1e-12)
    np.testing.assert_allclose(series.theta, [r["theta"] for r in track], atol=1e-12)


def test_quaternion_round_trip_in_every_branch() -> None:
    rng = np.random.default_rng(0)
    angles = [0.0, np.pi, np.pi - 1e-9, 2.0]
    for angle in angles:
        for _ in range(4):
            axis = rng.normal(size=3)
            axis /= np.linalg.norm(axis)
            k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
            rot = np.eye(3) + np.sin(angle) * k + (1 - np.cos(angle)) * k @ k
            np.testing.assert_allclose(_matrix(quaternion(rot)), rot, atol=1e-12)


TRIANGLE = PathConfig(
    shape="polygon",
    vertices=[[0.015, 0.0], [-0.0075, 0.013], [-0.0075, -0.013]],
    z=0.045,
    duration=7.0,
)


@pytest.mark.parametrize("cfg", ["circle", TRIANGLE], ids=["circle", "triangle"])
def test_reference_polyline_follows_the_path(cfg: str | PathConfig) -> None:
    path = make_path(cfg)
    points = path_polyline(path, n=50)
    assert points.shape[1] == 3 and len(points) >= 50
    np.testing.assert_allclose(points[0], path.position(0.0))
    np.testing.assert_allclose(points[-1], path.position(path.duration))
    assert len(path.key_times) == (0 if cfg == "circle" else 4)
    for tau in path.key_times:  # the corners are on the line
        assert np.min(np.linalg.norm(points - path.position(tau), axis=1)) < 1e-12


def test_layout_shows_the_log_channels(run: tuple, robot: RobotModel) -> None:
    _, log = run
    layout = json.loads(LAYOUT.read_text())
    panels = layout["configById"]
    (three_d,) = [v for k, v in panels.items() if k.startswith("3D!")]
    assert three_d["followTf"] == "base" and set(three_d["topics"]) <= set(log)
    (rosout,) = [v for k, v in panels.items() if k.startswith("RosOut!")]
    assert rosout["topicToRender"] == "/log"
    plotted = [p["value"] for k, v in panels.items() if k.startswith("Plot!") for p in v["paths"]]
    assert "/tip.error_norm_mm" in plotted
    first = json.loads(log[MOTOR_STATE][0][2].data)
    for value in plotted:  # every plotted field is in the log
        topic, *fields = value.split(".")
        message = first if topic == MOTOR_STATE else json.loads(log[topic][0][2].data)
        for field in fields:
            message = message[field]
    referenced = json.dumps(layout["layout"])
    assert all(panel in referenced for panel in panels)
