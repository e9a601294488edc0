"""A user's own robot data: import a CSV, train and evaluate on it unchanged."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

from himpc_cli.cli import app

runner = CliRunner()


def planar_snake_log(path: Path, n: int = 400, seed: int = 1) -> None:
    """A 3-tendon planar continuum-like robot logged in mm and degrees, with torques."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) * 0.05
    motors = np.column_stack(
        [30 * np.sin(0.3 * t), 20 * np.sin(0.5 * t + 1), 25 * np.cos(0.4 * t)]
    )  # degrees
    q = np.deg2rad(motors) * 0.5
    angles = np.cumsum(q, axis=1)
    x = 20 * np.sin(angles).sum(axis=1)
    z = 20 * np.cos(angles).sum(axis=1)
    y = 2.0 * np.sin(angles[:, 2])
    tip = np.column_stack([x, y, z]) + rng.normal(0.0, 0.1, (n, 3))  # mm
    torque = 5.0 * np.sin(q) + rng.normal(0, 0.05, (n, 3))  # mN·m
    frame = pd.DataFrame(
        {
            "time_s": t,
            "m1_deg": motors[:, 0],
            "m2_deg": motors[:, 1],
            "m3_deg": motors[:, 2],
            "tip_x_mm": tip[:, 0],
            "tip_y_mm": tip[:, 1],
            "tip_z_mm": tip[:, 2],
            "tau1": torque[:, 0],
            "tau2": torque[:, 1],
            "tau3": torque[:, 2],
        }
    )
    frame.to_csv(path, index=False)


IMPORT_ARGS = [
    "robot_name=planar_snake",
    "columns.motors=[m1_deg,m2_deg,m3_deg]",
    "columns.tip=[tip_x_mm,tip_y_mm,tip_z_mm]",
    "columns.torques=[tau1,tau2,tau3]",
    "columns.time=time_s",
    "units.angle_to_rad=0.017453292519943295",
    "units.length_to_m=0.001",
    "units.torque_to_nm=0.001",
    "noise.tip_position_std=1e-4",
    "noise.motor_torque_std=5e-5",
]


@pytest.fixture(scope="module")
def user_csv(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("user") / "snake_log.csv"
    planar_snake_log(path)
    return path


def test_import_train_evaluate_user_csv(user_csv: Path, tmp_path: Path) -> None:
    root = f"paths.root={tmp_path}"
    result = runner.invoke(app, ["import-data", f"file={user_csv}", root, *IMPORT_ARGS])
    assert result.exit_code == 0, result.output
    dataset_id = result.output.strip().splitlines()[-1]
    assert dataset_id.startswith("ds-")
    manifest = json.loads((tmp_path / "datasets" / dataset_id / "manifest.json").read_text())
    assert manifest["robot"]["name"] == "planar_snake"
    assert manifest["n_samples"] == 400
    # the paper's training settings (own_data.mode=off): the own-data defaults (seeds,
    # architecture candidates) are tested in test_own_data_model.py
    result = runner.invoke(
        app, ["train-bnn", root, "bnn=smoke", "bnn.train.max_epochs=40", "own_data.mode=off"]
    )
    assert result.exit_code == 0, result.output
    model_id = result.output.strip().splitlines()[-1]
    model = json.loads((tmp_path / "models" / model_id / "manifest.json").read_text())
    kin = model["groups"]["kinematic"]
    assert kin["columns"]["inputs"] == ["theta_0", "theta_1", "theta_2"]
    assert kin["columns"]["baseline"] == []  # no approximate model: P is learnt directly
    assert kin["bnn"]["spec"]["n_inputs"] == 3
    assert model["groups"]["dynamic"]["bnn"]["spec"]["n_networks"] == 3
    # asked for, the paper's tests need curves and a robot the imported data lack
    result = runner.invoke(app, ["evaluate-model", root, "paper_tests=on"])
    assert result.exit_code == 2 and "heldout.trajectory=null" in result.output
    result = runner.invoke(
        app, ["evaluate-model", root, "paper_tests=on", "heldout.trajectory=null"]
    )
    assert result.exit_code == 2 and "selfmotion.enabled=true" in result.output
    result = runner.invoke(app, ["evaluate-model", root])  # paper_tests=auto: both off
    assert result.exit_code == 0, result.output
    assert "tests are off on imported data" in result.output
    eval_id = result.output.strip().splitlines()[-1]
    table = pd.read_csv(tmp_path / "evaluations" / eval_id / "table_I_kinematic.csv")
    assert list(table.columns[1:]) == ["x", "y", "z"]
    dyn = pd.read_csv(tmp_path / "evaluations" / eval_id / "table_I_dynamic.csv")
    assert list(dyn.columns[1:]) == ["m1_deg", "m2_deg", "m3_deg"]
    # the tip spans tens of mm; a learnt model must do far better than its spread
    assert table.iloc[1, 1:].max() < 5.0


def test_reimport_reuses_the_dataset(user_csv: Path, tmp_path: Path) -> None:
    args = ["import-data", f"file={user_csv}", f"paths.root={tmp_path}", *IMPORT_ARGS]
    first = runner.invoke(app, args)
    second = runner.invoke(app, args)
    assert first.exit_code == second.exit_code == 0
    assert "reusing" in second.output
    assert first.output.strip().splitlines()[-1] == second.output.strip().splitlines()[-1]


@pytest.mark.parametrize(
    "override, message",
    [
        (
            "columns.motors=[m1_deg,m2_deg,nope]",
            "columns.motors: snake_log.csv has no column(s) nope",
        ),
        ("columns.tip=[tip_x_mm,tip_y_mm]", "columns.tip: needs the 3 tip position columns"),
    ],
)
def test_bad_column_mapping(user_csv: Path, tmp_path: Path, override: str, message: str) -> None:
    args = ["import-data", f"file={user_csv}", f"paths.root={tmp_path}", *IMPORT_ARGS, override]
    result = runner.invoke(app, args)
    assert result.exit_code == 2
    assert message in result.output
    assert "Traceback" not in result.output
    assert not (tmp_path / "datasets").exists() or not any((tmp_path / "datasets").iterdir())


def test_missing_file_and_nan(tmp_path: Path, user_csv: Path) -> None:
    missing = runner.invoke(
        app,
        ["import-data", f"file={tmp_path / 'none.csv'}", f"paths.root={tmp_path}", *IMPORT_ARGS],
    )
    assert missing.exit_code == 2 and "no such file" in missing.output
    frame = pd.read_csv(user_csv)
    frame.loc[[3, 7], "tip_y_mm"] = np.nan
    bad = tmp_path / "bad.csv"
    frame.to_csv(bad, index=False)
    result = runner.invoke(
        app, ["import-data", f"file={bad}", f"paths.root={tmp_path}", *IMPORT_ARGS]
    )
    assert result.exit_code == 2
    assert "column 'tip_y_mm' of bad.csv has NaN/inf values (first rows [3, 7])" in result.output
