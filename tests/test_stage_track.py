"""``himpc track`` through the real CLI: run artifacts of the three controllers, their
log, metrics, tables and figures; determinism; bounds; the safety cap; bad input.

One smoke dataset and model per module (``collect collection=smoke``, ``train-bnn
bnn=smoke``); the runs use a 6 s circle (plus the approach from home) so each takes a few
seconds. Every stage call goes through ``himpc_cli.cli.app`` in process (Hydra proper).
"""

from __future__ import annotations

import csv
import io
import json
import math
import shutil
from collections import Counter
from pathlib import Path
from typing import Any

import matplotlib.image as mpimg
import numpy as np
import pytest
from cli_helpers import assert_user_error, himpc, last_line, smoke_store
from figure_checks import assert_figure_pair
from mcap.reader import make_reader
from omegaconf import OmegaConf
from typer.testing import Result

from himpc_cli.config.schema import TrackStageConfig
from himpc_cli.control.config import PATH_PRESETS, PathConfig
from himpc_cli.hydra_bridge import StageSpec, compose_config, run_hydra, split_hydra
from himpc_cli.stages.track import objective
from himpc_cli.store import ArtifactStore
from himpc_cli.tracking.config import ControllerConfig, TrackSettings
from himpc_cli.tracking.foxglove import CHANNEL_SCHEMAS
from himpc_cli.tracking.metrics import STATUS_CLASSES
from himpc_cli.tracking.runlog import CHANNELS, EVENTS, MOTOR_STATE

SHORT = ["path.duration=6"]
"""A 6 s circle: 30 to 70 tracking steps after the approach (the smoke model is rough, so
the scaling factor slows the run down; 3 s circles hit the 3 T safety cap)."""
FILES = {
    "log.mcap",
    "config.yaml",
    "metrics.json",
    "table_II.csv",
    "table_II.md",
    "table_II.tex",
    "summary.md",
    "path.png",
    "uncertainty.png",
    "path.pdf",
    "uncertainty.pdf",
}
POSITION_BOUNDS = np.array([280.0, 55.0, 47.0, 74.0, 74.0])


@pytest.fixture(scope="module")
def root(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A store with one smoke dataset and one smoke model."""
    path = tmp_path_factory.mktemp("track") / "store"
    smoke_store(path)
    return path


def track(root: Path, *overrides: str) -> Result:
    return himpc("track", *SHORT, f"paths.root={root}", *overrides)


def run_dir(root: Path, result: Result) -> Path:
    assert result.exit_code == 0, result.stdout + result.stderr
    folder = root / "runs" / last_line(result)
    assert folder.is_dir()
    return folder


def read_log(folder: Path) -> dict[str, list[dict[str, Any]]]:
    messages: dict[str, list[dict[str, Any]]] = {}
    with open(folder / "log.mcap", "rb") as f:
        for _, channel, message in make_reader(f).iter_messages():
            messages.setdefault(channel.topic, []).append(json.loads(message.data))
    return messages


def metrics_of(folder: Path) -> dict[str, Any]:
    return json.loads((folder / "metrics.json").read_text())


@pytest.fixture(scope="module")
def himpc_run(root: Path) -> tuple[Path, Result]:
    result = track(root)
    return run_dir(root, result), result


# ----------------------------------------------------------------------- config tree
def _job(*overrides: str) -> TrackStageConfig:
    job, _ = split_hydra(compose_config("track", list(overrides)))
    return OmegaConf.to_object(job)


def test_default_groups_equal_schema_defaults() -> None:
    cfg = _job()
    assert cfg.controller == ControllerConfig()
    assert cfg.run == TrackSettings()
    assert cfg.path == PathConfig() == PATH_PRESETS["circle"]
    assert _job("controller=primary").controller == ControllerConfig(kind="primary")
    assert _job("controller=pinv").controller == ControllerConfig(kind="pinv")
    for name in ("square", "circle10"):
        assert _job(f"path={name}").path == PATH_PRESETS[name]


# ----------------------------------------------------------------------- the artifact
@pytest.mark.slow  # a module fixture of a full stage run: in CI's slow list
def test_himpc_run_artifact(himpc_run: tuple[Path, Result]) -> None:
    folder, result = himpc_run
    assert {p.name for p in folder.iterdir()} == FILES | {"manifest.json"}
    assert "Table II(a)" in result.stdout and "Table II(b)" in result.stdout
    manifest = json.loads((folder / "manifest.json").read_text())
    model_id = manifest["lineage"]["model"]
    assert model_id.startswith("md-") and manifest["lineage"]["dataset"].startswith("ds-")
    assert manifest["completed"] is True

    m = metrics_of(folder)
    assert m["controller"] == "himpc" and m["completed"] and m["T"] == 6.0
    assert m["T_act"] >= 6.0 - 1e-9 and 0.0 < m["s_mean"] <= 1.0
    for key in ("err_mean_mm", "err_max_mm", "sigma_p_mean_mm"):
        assert all(math.isfinite(v) and v >= 0 for v in m[key].values()), key
    for key in ("err_norm_mean_mm", "sigma_p_norm_mean_mm", "sigma_tau_norm_mean"):
        assert math.isfinite(m[key]) and m[key] > 0, key
    assert m["solve_time"]["primary"]["median_ms"] > 0
    assert m["solve_time"]["secondary"]["n"] > 0
    assert m["n_approach_steps"] > 0 and m["n_steps"] >= 30
    # every tracking step is counted once per MPC, in some status class
    for mpc in ("primary", "secondary"):
        c = m["solver_status"][mpc]
        assert c["steps"] == m["n_steps"] == sum(c[k] for k in STATUS_CLASSES)
        assert "line_search" not in c  # each status under its own name
    assert sum(m["sources"].values()) == m["n_steps"]
    assert m["fallbacks"] == m["n_steps"] - m["sources"].get("secondary", 0)
    assert isinstance(m["any_violation"], bool) and m["rejected_track_commands"] == 0

    log = read_log(folder)
    assert set(log) == set(CHANNELS) | {EVENTS, MOTOR_STATE} | set(CHANNEL_SCHEMAS)
    n = m["n_steps"] + m["n_approach_steps"]
    for channel in [*CHANNELS, MOTOR_STATE, "/tf", "/scene"]:
        assert len(log[channel]) == n, channel
    phases = Counter(msg["phase"] for msg in log["/tip"])
    assert phases == {"approach": m["n_approach_steps"], "track": m["n_steps"]}
    kinds = [e["kind"] for e in log[EVENTS]]
    assert kinds[0] == "phase" and kinds[-1] == "finished"
    last = log["/reference"][-1]
    assert last["tau"] == pytest.approx(6.0) and last["phase"] == "track"
    assert set(log["/tip"][0]["true"]) == {"x", "y", "z"}
    assert len(log["/motors"][0]["theta"]) == 5
    assert {m["source"] for m in log["/mpc"] if m["phase"] == "track"} <= {
        "secondary",
        "primary",
        "shifted_plan",
        "hold",
    }
    with open(folder / "log.mcap", "rb") as f:
        meta = {r.name: r.metadata for r in make_reader(f).iter_metadata()}
    assert meta["himpc.run"]["run"] == folder.name

    header = next(csv.reader(io.StringIO((folder / "table_II.csv").read_text())))
    assert header[:5] == ["shape", "control", "T_s", "T_act_s", "s_mean"]
    assert "tau_max_yaw" in header and header[-1] == "any_violation"
    assert "Table II(a)" in (folder / "table_II.md").read_text()
    assert r"\begin{tabular}" in (folder / "table_II.tex").read_text()
    for png in ("path.png", "uncertainty.png"):
        image = mpimg.imread(folder / png)
        assert image.ndim == 3 and image.shape[0] > 200
        assert_figure_pair(folder, png.removesuffix(".png"))
    config = OmegaConf.load(folder / "config.yaml")
    assert config.controller.kind == "himpc" and config.path.duration == 6.0
    # the start posture puts the BNN-corrected tip on the first point of the path
    assert m["start_residual_mm"] < 0.05
    assert "start" in kinds
    # no tip feedback by default: no disturbance estimate
    assert all(all(v is None for v in msg["disturbance"].values()) for msg in log["/prediction"])


@pytest.mark.slow  # a module fixture of a full stage run: in CI's slow list
def test_figures_read_the_approach_apart_from_the_log(himpc_run: tuple[Path, Result]) -> None:
    """The comparison figures' reader gives the approach and the tracking steps of a real
    run log apart (t ≤ 0: before the tracking); the approach ends at the path's start."""
    from himpc_cli.comparison.runlog import read_track_series

    folder, _ = himpc_run
    m = metrics_of(folder)
    s = read_track_series((folder / "log.mcap").read_bytes())
    assert len(s.t) == m["n_steps"] and len(s.approach_t) == m["n_approach_steps"] > 0
    assert np.all(s.approach_t <= 0) and np.all(np.diff(s.approach_t) > 0)
    assert s.approach_tip.shape == (m["n_approach_steps"], 3)
    # the approach ends where the tracking starts (one period of motion apart)
    assert np.linalg.norm(s.approach_tip[-1] - s.tip[0]) < 0.002
    t, tip, _ = s.lead_in(0)
    assert len(t) == m["n_approach_steps"] + 1


@pytest.mark.slow  # a module fixture of a full stage run: in CI's slow list
def test_same_config_reuses_run(root: Path, himpc_run: tuple[Path, Result]) -> None:
    folder, _ = himpc_run
    before = (folder / "log.mcap").stat().st_mtime_ns
    again = track(root)
    assert again.exit_code == 0, again.stderr
    assert last_line(again) == folder.name
    assert "exists: reused (nothing computed)" in again.stdout and "Table II(a)" in again.stdout
    assert (folder / "log.mcap").stat().st_mtime_ns == before
    # a setting the chosen kind does not use does not change the id
    assert last_line(track(root, "controller.pinv.damping=0.1")) == folder.name
    assert last_line(track(root, "controller.observer.gain=0.9")) == folder.name


@pytest.mark.slow  # a module fixture of a full stage run: in CI's slow list
def test_stage_returns_mean_error_to_hydra(root: Path, himpc_run: tuple[Path, Result]) -> None:
    folder, _ = himpc_run
    spec = StageSpec("track", "track", "himpc_cli.stages.track:run_track")
    reports = run_hydra(spec, [*SHORT, f"paths.root={root}"], multirun=False)
    assert reports[0]["status"] == "ok"
    m = metrics_of(folder)
    # the sweep objective: the mean error plus the penalties (tests/test_tracking_accounting)
    assert float(reports[0]["result"]) == pytest.approx(objective(m))
    assert float(reports[0]["result"]) >= m["err_norm_mean_mm"]
    if m["fallbacks"] == 0 and m["n_violations"] == 0 and m["rejected_track_commands"] == 0:
        assert float(reports[0]["result"]) == pytest.approx(m["err_norm_mean_mm"])


@pytest.mark.slow  # a module fixture of a full stage run: in CI's slow list
def test_mpc_runs_keep_bounds(himpc_run: tuple[Path, Result], root: Path) -> None:
    primary = run_dir(root, track(root, "controller=primary"))
    for folder in (himpc_run[0], primary):
        m = metrics_of(folder)
        assert max(m["vel_max"]) <= 100.0 and max(m["cmd_vel_max"]) <= 100.0
        assert not m["violations"]["velocity"].count(True)
        assert m["rejected_commands"] == 0
        cmd = np.array([msg["theta_cmd"] for msg in read_log(folder)["/motors"]])
        assert np.all(np.abs(cmd) <= POSITION_BOUNDS)
    assert metrics_of(primary)["controller"] == "primary"
    assert metrics_of(primary)["solve_time"]["secondary"]["n"] == 0


@pytest.mark.slow  # a module fixture of a full stage run: in CI's slow list
def test_pinv_runs(root: Path) -> None:
    folder = run_dir(root, track(root, "controller=pinv"))
    m = metrics_of(folder)
    assert m["controller"] == "pinv" and m["completed"] and m["s_mean"] == 1.0
    assert m["T_act"] == pytest.approx(6.0)
    assert set(m["sources"]) == {"pinv"}
    assert m["rejected_commands"] == 0  # damped and clipped into the bounds
    clamped = [msg["clamped"] for msg in read_log(folder)["/mpc"] if msg["phase"] == "track"]
    assert sum(clamped) == m["clamped"]


@pytest.mark.slow
def test_tip_feedback_run(root: Path, himpc_run: tuple[Path, Result]) -> None:
    folder = run_dir(root, track(root, "controller.feedback=tip"))
    assert folder.name != himpc_run[0].name
    m = metrics_of(folder)
    assert m["completed"] and m["rejected_commands"] == 0
    assert m["feedback"] == "tip" and metrics_of(himpc_run[0])["feedback"] == "none"
    assert json.loads((folder / "manifest.json").read_text())["feedback"] == "tip"
    log = read_log(folder)
    est = np.array(
        [
            [msg["disturbance"][a] for a in "xyz"]
            for msg in log["/prediction"]
            if msg["phase"] == "track"
        ],
        dtype=float,
    )
    assert np.all(np.isfinite(est)) and np.abs(est).max() > 0.0
    assert all(
        v is None
        for msg in log["/prediction"]
        if msg["phase"] == "approach"
        for v in msg["disturbance"].values()
    )


@pytest.mark.slow
def test_run_is_reproducible_in_another_store(
    root: Path, tmp_path: Path, himpc_run: tuple[Path, Result]
) -> None:
    """The module's Hi-MPC run repeated from scratch in a fresh store with the same dataset
    and model: the same id, identical metrics (but the wall-clock timings) and identical
    logged commands."""
    copy = tmp_path / "store"
    for kind in ("datasets", "models"):
        shutil.copytree(root / kind, copy / kind)
    results = []
    for folder in (himpc_run[0], run_dir(copy, track(copy))):
        m = metrics_of(folder)
        for key in ("wall_time_s", "solve_time"):
            m.pop(key)
        motors = [msg["theta_cmd"] for msg in read_log(folder)["/motors"]]
        results.append((folder.name, m, motors))
    assert results[0] == results[1]


# ----------------------------------------------------------------------- bad input
@pytest.mark.parametrize(
    ("overrides", "parts"),
    [
        (["controller=nope"], ["controller: unknown option 'nope'", "himpc"]),
        (["path=oval"], ["path: unknown option 'oval'", "circle10"]),
        (
            ["controller.primary.weights.position=[1,2]"],
            ["controller.primary.weights.position", "needs 1 or 3 entries"],
        ),
        (
            ["controller.secondary.weights.torque=[1,2]"],
            ["controller.secondary.weights.torque", "needs 1 or 5 entries"],
        ),
        (["controller.pinv.gain=[1,2]", "controller=pinv"], ["controller.pinv.gain"]),
        (["controller.secondary.horizon=5"], ["controller.secondary.horizon", "must equal"]),
        (
            ["controller.primary.velocity_envelope_floor=-1"],
            ["controller.primary.velocity_envelope_floor", "must be >= 0"],
        ),
        (
            ["controller.secondary.velocity_envelope=-3"],
            ["controller.secondary.velocity_envelope", "must be >= 0"],
        ),
        (
            ["controller.secondary.tightening_cap=2"],
            ["controller.secondary.tightening_cap", "must be in [0, 1]"],
        ),
        (
            ["controller.primary.solver.extra_iterations_infeasible=-1"],
            ["controller.primary.solver.extra_iterations_infeasible", "integer >= 0"],
        ),
        (["controller.primary.max_acceleration=nan"], ["controller.primary.max_acceleration"]),
        (["controller.feedback=camera"], ["controller.feedback", "none, tip"]),
        (
            ["controller.feedback=tip", "controller.observer.period=0.3"],
            ["controller.observer.period", "multiple of the control period"],
        ),
        (["controller.feedback=tip", "controller.observer.gain=0"], ["controller.observer.gain"]),
        (["path.size=0.05"], ["path:", "outside the workspace", "nothing was run"]),
        (["model=md-000000000000"], ["no model 'md-000000000000'"]),
    ],
)
def test_bad_input_is_one_line_error(root: Path, overrides: list[str], parts: list[str]) -> None:
    runs = sorted((root / "runs").iterdir()) if (root / "runs").is_dir() else []
    assert_user_error(track(root, *overrides), *parts)
    assert (sorted((root / "runs").iterdir()) if (root / "runs").is_dir() else []) == runs


def _fake_model(root: Path, tmp_path: Path, edit: Any, drop: str | None = None) -> Path:
    """A copy of the store whose only model has an edited manifest (and maybe a group
    dropped), written as a new valid artifact."""
    copy = tmp_path / "store"
    shutil.copytree(root / "datasets", copy / "datasets")
    store = ArtifactStore(root)
    model_id = store.resolve("models", "latest")
    folder = store.path("models", model_id)
    manifest = json.loads((folder / "manifest.json").read_text())
    files = {
        name: (folder / name).read_bytes() for name in manifest["files"] if name != f"{drop}.npz"
    }
    if drop:
        manifest["groups"].pop(drop)
    edit(manifest)
    for key in ("id", "kind", "schema_version", "created", "files"):
        manifest.pop(key)
    ArtifactStore(copy).write_artifact("models", "md-fake00000000", files, manifest)
    return copy


@pytest.mark.slow  # a module fixture of a full stage run: in CI's slow list
def test_posterior_defaults_are_recorded(himpc_run: tuple[Path, Result]) -> None:
    """The default run controls with the Laplace posterior of both groups, both
    recorded."""
    default = json.loads((himpc_run[0] / "manifest.json").read_text())
    assert default["posterior"] == "laplace" and default["config"]["posterior"] == "laplace"
    assert default["dynamic_posterior"] == "laplace"
    assert "dynamic_posterior" not in default["config"]  # unset: as posterior


@pytest.mark.slow
def test_meanfield_run_is_another_run(root: Path, himpc_run: tuple[Path, Result]) -> None:
    """``posterior=meanfield`` is another run, recorded as such, for both groups."""
    folder = run_dir(root, track(root, "posterior=meanfield"))
    assert folder != himpc_run[0]
    manifest = json.loads((folder / "manifest.json").read_text())
    assert manifest["posterior"] == "meanfield" == manifest["config"]["posterior"]
    assert manifest["dynamic_posterior"] == "meanfield"
    assert metrics_of(folder)["n_steps"] > 0


def test_model_without_dynamic_group(root: Path, tmp_path: Path) -> None:
    copy = _fake_model(root, tmp_path, lambda m: None, drop="dynamic")
    assert_user_error(track(copy), "md-fake00000000", "no dynamic group")


def test_model_of_another_robot(root: Path, tmp_path: Path) -> None:
    def rename(manifest: dict[str, Any]) -> None:
        manifest["robot"]["name"] = "other_robot"

    copy = _fake_model(root, tmp_path, rename)
    # the model's robot disagrees with its dataset's: forged lineage, refused on load
    assert_user_error(
        track(copy),
        "forged or inconsistent lineage",
        "not 'other_robot'",
        "'micro_iges'",
        "himpc store repair",
    )


def test_model_that_does_not_fit_its_robot(root: Path, tmp_path: Path) -> None:
    def four_motors(manifest: dict[str, Any]) -> None:
        manifest["dataset_config"]["robot"]["active_motors"] = [1, 2, 3, 4]

    copy = _fake_model(root, tmp_path, four_motors)
    # the model's dataset_config disagrees with its dataset's config: forged lineage
    assert_user_error(
        track(copy),
        "forged or inconsistent lineage",
        "has another robot config than the model records",
    )


def test_model_without_robot_lineage(root: Path, tmp_path: Path) -> None:
    copy = _fake_model(root, tmp_path, lambda m: m.pop("dataset_config"))
    assert_user_error(track(copy), "records no robot and noise config")
