"""The collect stage end to end on the smoke config: content, determinism, bad targets."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

from himpc_cli.cli import app
from himpc_cli.store import ArtifactStore

runner = CliRunner()


def collect(root: Path, *overrides: str) -> tuple[int, str]:
    result = runner.invoke(app, ["collect", "collection=smoke", f"paths.root={root}", *overrides])
    return result.exit_code, result.output


@pytest.fixture(scope="module")
def smoke(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, pd.DataFrame, dict]:
    root = tmp_path_factory.mktemp("collect")
    code, output = collect(root)
    assert code == 0, output
    frame, manifest = ArtifactStore(root).load_dataset(output.strip().splitlines()[-1])
    return root, frame, manifest


def test_dataset_content(smoke: tuple[Path, pd.DataFrame, dict]) -> None:
    _, frame, manifest = smoke
    assert len(frame) == 300
    assert set(frame["trajectory"]) == {0, 1, 2}
    assert (frame["split"] == "test").sum() == 90
    for col in [
        "t",
        "theta_cmd_0",
        "theta_4",
        "theta_dot_2",
        "tau_3",
        "tau_true_1",
        "p_app_x",
        "p_y",
        "p_true_z",
    ]:
        assert col in frame.columns and np.isfinite(frame[col]).all()
    # the commands place the approximate model's tip on the circles
    radius = np.hypot(frame["p_app_x"], frame["p_app_y"])
    for k, r in enumerate([0.013, 0.015, 0.017]):
        np.testing.assert_allclose(radius[frame["trajectory"] == k], r, atol=2e-4)
    # measured = true + noise of the configured size
    noise = (
        frame[["p_x", "p_y", "p_z"]].to_numpy()
        - frame[["p_true_x", "p_true_y", "p_true_z"]].to_numpy()
    )
    assert 0.7e-4 < noise.std() < 1.3e-4
    err = manifest["approx_model_error"]
    assert 1.0 < err["mean_mm"] < 10.0  # the default alternating link-length errors: ~3.2 mm
    assert manifest["noise"]["tip_position_std"] == 1e-4
    assert manifest["robot"]["name"] == "micro_iges"
    # motor torques stay inside the ±10 N·m bounds on this moderate motion
    assert frame[[f"tau_true_{i}" for i in range(5)]].abs().to_numpy().max() < 10.0


def test_same_config_same_id_and_data(
    smoke: tuple[Path, pd.DataFrame, dict], tmp_path: Path
) -> None:
    root, frame, manifest = smoke
    code, output = collect(root)
    assert code == 0 and "reusing" in output
    assert output.strip().splitlines()[-1] == manifest["id"]
    code, output = collect(tmp_path)
    assert code == 0 and output.strip().splitlines()[-1] == manifest["id"]
    again, _ = ArtifactStore(tmp_path).load_dataset(manifest["id"])
    pd.testing.assert_frame_equal(frame, again)


def test_other_seed_other_id(smoke: tuple[Path, pd.DataFrame, dict], tmp_path: Path) -> None:
    code, output = collect(tmp_path, "seed=1")
    assert code == 0 and output.strip().splitlines()[-1] != smoke[2]["id"]


def test_unreachable_circle_names_trajectory_and_point(tmp_path: Path) -> None:
    code, output = collect(tmp_path, "collection.radii=[0.08,0.015,0.017]")
    assert code == 2
    line = output.strip().splitlines()[-1]
    assert line.startswith("error: collection circle 0 (r = 80 mm): target unreachable")
    assert "point 0 at [79.8" in line and "Traceback" not in output
    assert not (tmp_path / "datasets").exists() or not any((tmp_path / "datasets").iterdir())


def test_too_fast_collection_is_refused(tmp_path: Path) -> None:
    code, output = collect(tmp_path, "collection.sample_period=0.01")
    assert code == 2
    assert "rad/s, beyond ±100 rad/s" in output and "Traceback" not in output
