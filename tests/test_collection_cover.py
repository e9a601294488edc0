"""collection=cover: planning, a smoke-size collection, coverage, excitation, determinism."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

from himpc_cli.cli import app
from himpc_cli.collection.cover import (
    cover_passes,
    nearest_distances,
    pass_postures,
    path_coverage,
    path_shape,
    plan_cover,
    resample_by_length,
)
from himpc_cli.config.collection import CoverCollectionConfig
from himpc_cli.config.path_group import load_path_configs
from himpc_cli.hydra_bridge import compose_config, split_hydra
from himpc_cli.robot.config import RobotConfig
from himpc_cli.robot.ik import IKSettings
from himpc_cli.robot.model import RobotModel
from himpc_cli.store import ArtifactStore

runner = CliRunner()
SMOKE = CoverCollectionConfig(n_samples=360, sample_period=0.2, pilot_iterations=2)


def configs(cfg: CoverCollectionConfig) -> dict:
    """The path configs of ``cfg.paths`` from the packaged ``path`` group."""
    return load_path_configs(cfg.paths, "collection.paths", searchpath=[])


def collect(root: Path, *overrides: str) -> tuple[int, str]:
    result = runner.invoke(
        app, ["collect", "collection=cover_smoke", f"paths.root={root}", *overrides]
    )
    return result.exit_code, result.output


@pytest.fixture(scope="module")
def robot() -> RobotModel:
    return RobotModel(RobotConfig())


@pytest.fixture(scope="module")
def smoke(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, pd.DataFrame, dict]:
    root = tmp_path_factory.mktemp("cover")
    code, output = collect(root)
    assert code == 0, output
    frame, manifest = ArtifactStore(root).load_dataset(output.strip().splitlines()[-1])
    return root, frame, manifest


def test_yaml_equals_schema_defaults() -> None:
    job, _ = split_hydra(compose_config("collect", ["collection=cover"]))
    from omegaconf import OmegaConf

    assert OmegaConf.to_object(job).collection == CoverCollectionConfig()
    job, _ = split_hydra(compose_config("collect", ["collection=cover_smoke"]))
    assert OmegaConf.to_object(job).collection == SMOKE


def test_plan_covers_every_path_within_bounds(robot: RobotModel) -> None:
    passes = cover_passes(SMOKE, configs(SMOKE), robot, IKSettings())
    assert [p.path for p in passes] == ["circle"] * 3 + ["square"] * 3 + ["circle10"] * 3
    assert sum(len(p.references) + p.from_home for p in passes) == SMOKE.n_samples
    assert [p.from_home > 0 for p in passes if p.excitation < 0] == [False, True, True]
    postures, sigma, excitation = pass_postures(robot, SMOKE, IKSettings(), passes)
    plan = plan_cover(robot, SMOKE, passes, postures, sigma, excitation)
    commands = np.vstack(plan.plans)
    assert np.all(np.abs(commands) <= robot.position_bounds)
    speeds = np.abs(np.diff(np.vstack([np.zeros(5), commands]), axis=0)) / SMOKE.sample_period
    assert np.all(speeds <= robot.velocity_bounds)
    assert plan.on_reference.sum() == sum(len(p.references) for p in passes)
    # the excitation reaches a few σ along the self-motions, never beyond the amplitude
    assert np.max(excitation) > 1.0
    assert np.all(excitation <= SMOKE.excitation_amplitude * np.sqrt(2) + 1e-9)


def test_excitation_keeps_the_approximate_tip_and_moves_the_posture(robot: RobotModel) -> None:
    cfg = dataclasses.replace(SMOKE, paths=["circle"])
    passes = cover_passes(cfg, configs(cfg), robot, IKSettings())
    postures, sigma, _ = pass_postures(robot, cfg, IKSettings(), passes)
    fk, _ = robot.approx.casadi_functions
    for p, q in zip(passes, postures, strict=True):
        tips = robot.approx.tip_positions(q)
        np.testing.assert_allclose(tips, p.references, atol=1e-8)
    moved = (
        np.abs(postures[1] - postures[0][:, :]).max(axis=0)
        if len(postures[1]) == len(postures[0])
        else None
    )
    spread_cover = np.ptp(postures[0], axis=0)
    spread_excited = np.ptp(np.vstack(postures[1:]), axis=0)
    assert moved is None or np.any(moved > 0.5 * sigma)
    assert np.any(spread_excited[1:] > 1.5 * spread_cover[1:])  # elbows/wrist move more


def test_too_fast_steps_are_bridged_never_commanded(robot: RobotModel) -> None:
    """A pass sampled too fast for the velocity bounds gets unrecorded bridges; no
    command of the run exceeds a bound (the backend would reject it)."""
    cfg = dataclasses.replace(SMOKE, paths=["circle"], n_samples=40)
    passes = cover_passes(cfg, configs(cfg), robot, IKSettings())
    postures, sigma, excitation = pass_postures(robot, cfg, IKSettings(), passes)
    fast = dataclasses.replace(cfg, sample_period=0.002)
    plan = plan_cover(robot, fast, passes, postures, sigma, excitation)
    assert any("bridge" in s.name and not s.recorded for s in plan.segments)
    commands = np.vstack(plan.plans)
    speeds = np.abs(np.diff(np.vstack([np.zeros(5), commands]), axis=0)) / fast.sample_period
    assert np.all(speeds <= robot.velocity_bounds)
    assert plan.on_reference.sum() == sum(len(p.references) for p in passes)


def test_recorded_bridges_add_samples_off_the_reference(robot: RobotModel) -> None:
    """``record_bridges``: the same commands, the bridges recorded with their pass's
    trajectory number; the reference mask marks them off the reference."""
    cfg = dataclasses.replace(SMOKE, paths=["circle"], n_samples=40, sample_period=0.002)
    passes = cover_passes(cfg, configs(cfg), robot, IKSettings())
    postures, sigma, excitation = pass_postures(robot, cfg, IKSettings(), passes)
    plain = plan_cover(robot, cfg, passes, postures, sigma, excitation)
    kept = plan_cover(
        robot, dataclasses.replace(cfg, record_bridges=True), passes, postures, sigma, excitation
    )
    np.testing.assert_array_equal(np.vstack(plain.plans), np.vstack(kept.plans))
    bridges = [(s, q) for s, q in zip(kept.segments, kept.plans, strict=True) if "bridge" in s.name]
    assert bridges and all(s.recorded and s.trajectory >= 0 for s, _ in bridges)
    recorded = sum(len(q) for s, q in zip(kept.segments, kept.plans, strict=True) if s.recorded)
    assert kept.on_reference.size == recorded
    assert kept.on_reference.sum() == plain.on_reference.sum()
    assert recorded == plain.on_reference.size + sum(len(q) for _, q in bridges)


@pytest.mark.slow  # a module fixture of a full stage run: in CI's slow list
def test_smoke_dataset_covers_the_paths(smoke: tuple[Path, pd.DataFrame, dict]) -> None:
    _, frame, manifest = smoke
    assert len(frame) == 360
    assert set(frame["trajectory"]) == set(range(9))
    cover = manifest["cover"]
    misses = [m["mean_mm"] for m in cover["measured_miss_per_run"]]
    assert len(misses) == SMOKE.pilot_iterations + 1
    assert misses[-1] < 0.5 * misses[0]  # the pilot corrections help (3.4 -> 1.3 mm)
    tips = frame[["p_true_x", "p_true_y", "p_true_z"]].to_numpy()
    # every point of the 15 mm circle is within 3 mm of a true tip of the data (the
    # default circles collection: 11 mm with all-positive link-length errors)
    circle = resample_by_length(path_shape(configs(SMOKE)["circle"]), 200)
    assert nearest_distances(circle, tips).max() < 3.0e-3
    assert manifest["path_coverage"]["circle"]["max_mm"] < 3.0
    assert set(manifest["path_coverage"]) == {"circle", "square", "circle10"}


@pytest.mark.slow  # a module fixture of a full stage run: in CI's slow list
def test_same_config_same_plan(robot: RobotModel) -> None:
    runs = []
    for _ in range(2):
        passes = cover_passes(SMOKE, configs(SMOKE), robot, IKSettings())
        runs.append(pass_postures(robot, SMOKE, IKSettings(), passes)[0])
    for a, b in zip(*runs, strict=True):
        np.testing.assert_array_equal(a, b)


@pytest.mark.slow
def test_same_config_same_id(smoke: tuple[Path, pd.DataFrame, dict], tmp_path: Path) -> None:
    _, frame, manifest = smoke
    code, output = collect(tmp_path)
    assert code == 0 and output.strip().splitlines()[-1] == manifest["id"]
    again, _ = ArtifactStore(tmp_path).load_dataset(manifest["id"])
    pd.testing.assert_frame_equal(frame, again)


def test_path_coverage_measures_distance() -> None:
    paths = load_path_configs(["circle"], "paths", searchpath=[])
    circle = resample_by_length(path_shape(paths["circle"]), 500)
    lifted = circle + np.array([0.0, 0.0, 0.002])
    result = path_coverage(lifted, np.array([0.0, 0.0, 0.05]), paths)
    assert result["circle"]["mean_mm"] == pytest.approx(2.0, abs=0.005)
    assert 2.0 <= result["circle"]["max_mm"] < 2.01


@pytest.mark.parametrize(
    "override, field",
    [
        ("collection.paths=[circle,spiral]", "collection.paths[1]"),
        ("collection.coverage_share=1.5", "collection.coverage_share"),
        ("collection.excitation_periods=[1.0]", "collection.excitation_periods"),
        ("collection.pilot_iterations=-1", "collection.pilot_iterations"),
    ],
)
def test_bad_cover_values_are_one_line_errors(tmp_path: Path, override: str, field: str) -> None:
    code, output = collect(tmp_path, override)
    assert code == 2 and field in output and "Traceback" not in output


def test_experiment_cover_collects_with_cover() -> None:
    job, _ = split_hydra(compose_config("reproduce", ["experiment=cover"]))
    assert list(job.experiment.collect) == ["collection=cover"]
    assert list(job.experiment.tracks) == ["circle", "square", "circle10"]


def test_pilot_correction_accepts_better_steps_and_backs_off_worse(robot: RobotModel) -> None:
    from himpc_cli.collection.cover import PilotCorrection

    theta = np.array([[40.0, -3.0, -12.0, 35.0, -6.0]] * 2)
    miss = np.array([[1e-3, 0.0, 0.0]] * 2)
    correction = PilotCorrection(robot)
    first = correction.next_postures([theta], [miss])[0]
    tips = robot.approx.tip_positions(first) - robot.approx.tip_positions(theta)
    np.testing.assert_allclose(tips, -miss, atol=1e-4)  # a Newton step on the miss
    # sample 0 halved its miss (gain -> 2), sample 1 doubled it (rejected, gain -> 0.5)
    second = correction.next_postures([first], [np.array([[0.5e-3, 0, 0], [2e-3, 0, 0]])])[0]
    assert correction.rejected == 1
    np.testing.assert_allclose(correction.gain, [2.0, 0.5])
    np.testing.assert_array_equal(correction.best[1], theta[1])
    step_back = robot.approx.tip_positions(second[1:]) - robot.approx.tip_positions(theta[1:])
    np.testing.assert_allclose(step_back, -0.5 * miss[1:], atol=1e-4)


def _user_path(folder: Path, name: str, vertices: list[list[float]]) -> Path:
    (folder / "path").mkdir(parents=True, exist_ok=True)
    corners = ", ".join(f"[{x}, {y}]" for x, y in vertices)
    (folder / "path" / f"{name}.yaml").write_text(
        "defaults:\n  - path_schema\n  - _self_\n\nshape: polygon\n"
        f"vertices: [{corners}]\nz: 0.045\nduration: 40.0\nstart: on_path\n"
    )
    return folder


@pytest.mark.slow
def test_cover_takes_a_user_path_from_config_dir(tmp_path: Path) -> None:
    """A path config of the user's own (``--config-dir``) is covered like a preset, its
    coverage reported by collect, and a same-named path of another shape is another
    dataset."""
    pentagon = [
        [0.008, 0.0],
        [0.0025, 0.0076],
        [-0.0065, 0.0047],
        [-0.0065, -0.0047],
        [0.0025, -0.0076],
    ]
    first = _user_path(tmp_path / "conf_a", "my_shape", pentagon)
    root = tmp_path / "store"
    code, output = collect(root, "--config-dir", str(first), "collection.paths=[my_shape]")
    assert code == 0, output
    assert "path my_shape: reference to the nearest true tip" in output
    dataset_id = output.strip().splitlines()[-1]
    frame, manifest = ArtifactStore(root).load_dataset(dataset_id)
    assert set(manifest["path_coverage"]) == {"my_shape"}
    assert manifest["path_coverage"]["my_shape"]["max_mm"] < 3.0
    assert manifest["covered_paths"]["my_shape"]["vertices"][0][:2] == pentagon[0]
    assert {p["name"].split()[0] for p in manifest["cover"]["passes"]} == {"my_shape"}
    triangle = [[0.008, 0.0], [-0.004, 0.007], [-0.004, -0.007]]
    second = _user_path(tmp_path / "conf_b", "my_shape", triangle)
    code, output = collect(root, "--config-dir", str(second), "collection.paths=[my_shape]")
    assert code == 0, output
    assert "already exists" not in output
    assert output.strip().splitlines()[-1] != dataset_id


def test_unknown_or_bad_cover_path_stores_nothing(tmp_path: Path) -> None:
    bad = _user_path(tmp_path / "conf", "flat", [[0.01, 0.0], [0.0, 0.01]])  # 2 corners
    for overrides, culprit in (
        (["collection.paths=[circle,no_such_path]"], "collection.paths[1]"),
        (["--config-dir", str(bad), "collection.paths=[flat]"], "collection.paths[0] (flat)"),
    ):
        code, output = collect(tmp_path / "store", *overrides)
        assert code == 2, output
        lines = [line for line in output.splitlines() if line.startswith("error:")]
        assert len(lines) == 1 and culprit in lines[0] and "Traceback" not in output
        assert not (tmp_path / "store" / "datasets").exists()


def test_path_lookup_keeps_the_running_hydra_state() -> None:
    """Looking a path up inside a running composition (a stage inside ``reproduce``)
    keeps Hydra's global state, which the study's later steps compose with (a cleared
    state lost the user's --config-dir for every later step)."""
    from hydra import initialize_config_dir
    from hydra.core.global_hydra import GlobalHydra

    from himpc_cli.config.schema import CONF_DIR

    GlobalHydra.instance().clear()
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        assert load_path_configs(["helix"], "collection.paths")["helix"].turns == 4.0
        assert GlobalHydra.instance().is_initialized()
