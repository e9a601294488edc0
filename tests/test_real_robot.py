"""The real robot of paper IV-B: its geometry and physics, the z-free collection IK, the
defect layer of the DART backend (backend=dart_real) and the config tree."""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np
import pytest
from omegaconf import OmegaConf

from himpc_cli.backends.config import DartBackendConfig, DartRealBackendConfig, NoiseConfig
from himpc_cli.backends.defects import DefectsConfig, MotorDefects
from himpc_cli.config.collection import CirclesXYCollectionConfig
from himpc_cli.config.schema import CollectStageConfig
from himpc_cli.errors import UserError
from himpc_cli.hydra_bridge import check_job_config, compose_config, split_hydra
from himpc_cli.robot.ik import IKSettings, PostureIK
from himpc_cli.robot.model import RobotModel

OFF = dict(
    backlash=[0.0] * 5,
    hysteresis=[0.0] * 5,
    position_lag=0.0,
    position_deadband=[0.0] * 5,
    home_offset_std=[0.0] * 5,
    tracker_rate=0.0,
)


def composed(*overrides: str) -> CollectStageConfig:
    job, _ = split_hydra(compose_config("collect", list(overrides)))
    return OmegaConf.to_object(job)


@pytest.fixture(scope="module")
def real_cfg() -> CollectStageConfig:
    return composed("robot=micro_iges_real", "collection=real", "backend=dart_real", "noise=real")


def test_real_groups_equal_their_schema_defaults(real_cfg):
    assert isinstance(real_cfg.backend, DartRealBackendConfig)
    assert real_cfg.backend.defects == DefectsConfig()
    assert dataclasses.replace(real_cfg.backend, defects=DefectsConfig()) == DartRealBackendConfig()
    assert isinstance(real_cfg.collection, CirclesXYCollectionConfig)
    assert real_cfg.collection == CirclesXYCollectionConfig(n_samples=2700, sample_period=0.2)
    assert real_cfg.noise == NoiseConfig(tip_position_std=3e-4, motor_torque_std=5e-5)


def test_bad_defect_and_axes_values_are_user_errors():
    for overrides, field in (
        (["backend=dart_real", "backend.defects.backlash=[0.1]"], "backend.defects.backlash"),
        (["collection=real", "collection.controlled_axes=[1,0]"], "collection.controlled_axes"),
    ):
        job, _ = split_hydra(compose_config("collect", overrides))
        with pytest.raises(UserError, match=field):
            check_job_config(job)


def test_xy_ik_leaves_z_free_and_every_training_circle_is_reachable(real_cfg):
    robot = RobotModel(real_cfg.robot)
    ik = PostureIK(
        robot.approx, robot.position_bounds, IKSettings(), real_cfg.robot.active_motors, axes=(0, 1)
    )
    from himpc_cli.collection.circles import collection_segments

    theta, first = np.zeros(4), True
    for segment in collection_segments(dataclasses.replace(real_cfg.collection, n_samples=60)):
        plan = ik.solve_path(segment.targets, theta, far_start=first)
        first, theta = False, plan[-1]
        tips = robot.approx.tip_positions(plan)
        np.testing.assert_allclose(tips[:, :2], segment.targets[:, :2], atol=1e-8)
        assert np.all(np.abs(plan) <= robot.position_bounds)
    # z was not imposed: the targets' z (47.5 ± 3 mm) is away from the tips' (52-54.5 mm)
    assert np.min(np.abs(tips[:, 2] - segment.targets[:, 2])) > 1e-3


def test_play_hysteresis_deadband_and_homing():
    cfg = dataclasses.replace(DefectsConfig(), **OFF)
    play = MotorDefects(dataclasses.replace(cfg, backlash=[0, 1.0, 0, 0, 0]), [1, 2], 0)
    out = play.advance(np.linspace([0, 0], [2.0, 2.0], 20), 1e-3)
    np.testing.assert_allclose(out[-1], [1.5, 2.0])  # lags by half the play
    back = play.advance(np.linspace([2.0, 2.0], [1.2, 1.2], 20), 1e-3)
    np.testing.assert_allclose(back[-1], [1.5, 1.2])  # reversal inside the play: stays
    hyst = MotorDefects(
        dataclasses.replace(cfg, hysteresis=[0, 0.4, 0, 0, 0], hysteresis_length=[1, 0.5, 1, 1, 1]),
        [1],
        0,
    )
    out = hyst.advance(np.linspace([0.0], [10.0], 100), 1e-3)
    assert out[-1, 0] == pytest.approx(10.0 - 0.4, abs=1e-6)  # saturated lag h
    dead = MotorDefects(
        dataclasses.replace(cfg, position_deadband=[0, 0.1, 0, 0, 0], position_lag=0.01), [1], 0
    )
    dead.advance(np.full((500, 1), 3.0), 1e-3)
    assert dead.motor[0] == pytest.approx(2.9, abs=1e-6)  # stops δ short
    homed = [
        MotorDefects(
            dataclasses.replace(cfg, home_offset_std=[0, 0.3, 0.3, 0, 0], session=s), [1, 2], 0
        ).offset
        for s in (0, 0, 1)
    ]
    np.testing.assert_array_equal(homed[0], homed[1])
    assert not np.allclose(homed[0], homed[2]) and np.all(np.abs(homed[0]) > 0)


def test_disabled_defects_are_the_dart_backend_exactly(real_cfg):
    from himpc_cli.backends.dart import DartBackend

    robot = RobotModel(real_cfg.robot)
    ideal = DartBackend(robot, DartBackendConfig(), real_cfg.noise, 3)
    off = DartBackend(
        robot,
        dataclasses.replace(
            real_cfg.backend, defects=dataclasses.replace(DefectsConfig(), enabled=False)
        ),
        real_cfg.noise,
        3,
    )
    for k in range(3):
        command = np.array([1.0, -0.5, 0.3, 0.2]) * (k + 1)
        a, b = ideal.step(command, 0.2), off.step(command, 0.2)
        np.testing.assert_array_equal(a.tip, b.tip)
        np.testing.assert_array_equal(a.tau, b.tau)


def test_real_torques_and_defects_on_the_backend(real_cfg):
    from himpc_cli.backends.dart import DartBackend

    robot = RobotModel(real_cfg.robot)
    backend = DartBackend(robot, dataclasses.replace(real_cfg.backend), real_cfg.noise, 0)
    home = backend.reset()
    assert np.linalg.norm(home.tip_true - robot.true.tip_positions(np.zeros(4))[0]) > 1e-5
    speed = 5.0  # rad/s on every motor: a normal motion of Table IV
    tips, taus = [], []
    for k in range(1, 11):
        obs = backend.step(np.full(4, speed * 0.2 * k), 0.2)
        tips.append(obs.tip)
        taus.append(obs.tau_true)
    taus = np.abs(np.array(taus[2:]))
    assert np.all(taus < 4.3e-3) and np.all(taus.max(axis=0) > 5e-5)
    np.testing.assert_allclose(obs.theta_dot, speed, rtol=0.05)
    np.testing.assert_allclose(obs.theta, backend.command - 0.1 - speed * 0.03, atol=0.02)
    # the tracker: 5 Hz frames held over faster control periods
    held = [backend.step(backend.command + 0.01 * (k + 1), 0.02).tip for k in range(10)]
    assert all(np.array_equal(held[0], h) for h in held[:9]) and not np.array_equal(
        held[0], held[9]
    )
    backend.close()


def test_command_directions_hold_through_standstills():
    from himpc_cli.collection.hysteresis import command_directions

    commands = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, -1.0], [0.5, -1.0], [0.5, -1.0]])
    np.testing.assert_array_equal(
        command_directions(commands), [[1, 1], [1, 1], [1, -1], [-1, -1], [-1, -1]]
    )


def _real_run(run_id: str, controller: str, role: str, tau: float) -> Any:
    from pathlib import Path

    from himpc_cli.comparison.gather import RunInfo

    path = {
        "shape": role,
        "size": 0.015 if role == "circle" else 0.02,
        "z": 0.052,
        "duration": 60.0 if role == "circle" else 75.0,
        "start": "on_path" if role == "circle" else "home",
    }
    metrics = {
        "controller": controller,
        "completed": True,
        "T": path["duration"],
        "T_act": path["duration"] + 5.0,
        "s_mean": 0.9,
        "n_steps": 300,
        "err_mean_mm": {"x": 1.0, "y": 0.5, "z": 0.2},
        "err_max_mm": {"x": 3.0, "y": 2.0, "z": 1.0},
        "motors": ["elbow1", "elbow2", "pitch", "yaw"],
        "velocity_bound": [100.0] * 4,
        "torque_bound": [4.3e-3] * 4,
        "vel_max": [5.0] * 4,
        "tau_max": [tau] * 4,
        "any_violation": tau > 4.3e-3,
        "solver_status": {},
    }
    manifest = {
        "controller": controller,
        "path": path,
        "robot": {"name": "micro_iges_real"},
        "lineage": {"model": "md-r", "dataset": "ds-r"},
    }
    return RunInfo(
        run_id,
        Path("/nonexistent"),
        manifest,
        metrics,
        {"controller": {"kind": controller}, "path": path},
    )


def test_real_tables_iii_iv_beside_the_papers_values():
    from himpc_cli.comparison.real import is_real, table_iii, table_iv
    from himpc_cli.comparison.tables import table_v

    evaluation = {
        "kinematic": {
            "labels": ["x", "y", "z"],
            "rmse_train": [1e-3 * 1e3] * 3,
            "rmse_test": [1.1, 1.0, 0.5],
        },
        "dynamic": {
            "labels": ["Elbow 1", "Elbow 2", "Pitch", "Yaw"],
            "rmse_train": [5e-5] * 4,
            "rmse_test": [6e-5] * 4,
        },
    }
    kin, dyn = (t for _, t in table_iii(evaluation, "md-r"))
    assert kin.rows[1][1][0].ours == 1.1 and kin.rows[1][1][0].paper == 1.114
    assert dyn.rows[0][1][3].ours == pytest.approx(0.05) and dyn.rows[0][1][3].paper == 1.414
    runs = [
        _real_run("run-a", "himpc", "circle", 4e-4),
        _real_run("run-b", "himpc", "square", 5e-3),
        _real_run("run-c", "pinv", "circle", 4e-4),
    ]
    assert is_real(runs)
    a, b = table_iv(runs)
    assert [r[0][2] for r in a.rows] == ["run-a", "run-b"]  # Hi-MPC only
    assert a.rows[0][1][1].paper == 89.7 and a.rows[1][1][1].paper == 101.2
    circle_tau, square_tau = b.rows[0][1][6], b.rows[1][1][6]  # elbow 1 torque
    assert circle_tau.ours == pytest.approx(0.4) and circle_tau.paper == 0.44
    assert not circle_tau.ours_mark and square_tau.ours_mark  # 5e-3 > 4.3e-3
    v = table_v(runs)
    assert {r[0][1] for r in v.rows} == {"Classical", "Hi-MPC"}


@pytest.mark.slow
def test_real_smoke_study(tmp_path):
    """``himpc reproduce experiment=real_smoke``: Tables III-V and Figs. 6-7 are written."""
    import csv
    import io
    from pathlib import Path

    from typer.testing import CliRunner

    from himpc_cli.cli import app

    root = tmp_path / "store"
    result = CliRunner().invoke(app, ["reproduce", "experiment=real_smoke", f"paths.root={root}"])
    assert result.exit_code == 0, result.stdout + result.stderr
    folder = Path(result.stdout.strip().splitlines()[-1]).parent
    for stem in ("table_III_kinematic", "table_III_dynamic", "table_IV_a", "table_IV_b", "table_V"):
        rows = list(csv.reader(io.StringIO((folder / f"{stem}.csv").read_text())))
        assert len(rows) >= 3 and any(h.endswith("_paper") for h in rows[0]), stem
    for name in ("fig6_paths.png", "fig7_errors_circle.png", "fig7_errors_square.png"):
        assert (folder / name).stat().st_size > 1000, name
    assert not (folder / "table_II_a.csv").exists()
