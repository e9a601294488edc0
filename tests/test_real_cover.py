"""experiment=real_cover: the real-robot study on data that cover the task
(collection=cover on the 4-motor tool through the emulated CANopen hardware with the
defects, at the EM tracker's 5 Hz) and the secondary's step extrapolation it tracks with."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from himpc_cli.cli import app
from himpc_cli.hydra_bridge import compose_config, split_hydra
from himpc_cli.store import ArtifactStore

runner = CliRunner()
EMULATED = [
    "robot=micro_iges_real",
    "noise=real",
    "backend=hardware",
    "backend.emulate=true",
    "backend.defects.enabled=true",
    "backend.drives.pdo_timeout=1.0",
    "backend.drives.heartbeat_timeout=2.0",
]


def test_real_cover_is_the_real_study_on_cover_data() -> None:
    """Same robot, backend, BNNs, controllers, paths and tracking as experiment=real; only
    the collection differs: the tracked paths at the tracker's period, 2700 samples."""
    cover, _ = split_hydra(compose_config("reproduce", ["experiment=real_cover"]))
    real, _ = split_hydra(compose_config("reproduce", ["experiment=real"]))
    for key in ("train_bnn", "evaluate_model", "track", "controllers", "tracks"):
        assert list(cover.experiment[key]) == list(real.experiment[key]), key
    collect = list(cover.experiment.collect)
    assert "collection=cover" in collect and "collection=real" in list(real.experiment.collect)
    assert "collection.paths=[circle_real,square_real]" in collect
    assert "collection.sample_period=0.2" in collect  # the tracker's 5 Hz
    assert set(EMULATED) <= set(collect)


def test_the_secondaries_extrapolate_and_the_primaries_do_not() -> None:
    """solver.trust_extrapolation is on for the Hi-MPC secondaries (the simulation's and
    the real tool's) and off for the primaries (their line search does not use it)."""
    for controller, expected in (("himpc_real", 3), ("himpc", 3)):
        job, _ = split_hydra(compose_config("track", [f"controller={controller}"]))
        assert job.controller.secondary.solver.trust_extrapolation == expected, controller
        assert job.controller.primary.solver.trust_extrapolation == 0, controller


@pytest.mark.slow
def test_cover_collects_on_the_emulated_real_robot(tmp_path: Path) -> None:
    """A smoke-size cover collection on the 4-motor tool through the emulator with the
    defects at 5 Hz: the pilot passes correct the measured miss, every row is recorded
    at the tracker's period, and both real paths' coverage is measured."""
    root = tmp_path / "store"
    result = runner.invoke(
        app,
        [
            "collect",
            *EMULATED,
            "collection=cover",
            "collection.paths=[circle_real,square_real]",
            "collection.sample_period=0.2",
            "collection.n_samples=160",
            "collection.pilot_iterations=1",
            f"paths.root={root}",
        ],
    )
    assert result.exit_code == 0, result.output
    frame, manifest = ArtifactStore(root).load_dataset(result.output.strip().splitlines()[-1])
    assert len(frame) == 160
    assert [c for c in frame.columns if c.startswith("theta_cmd_")] == [
        f"theta_cmd_{i}" for i in range(4)
    ]
    misses = [m["mean_mm"] for m in manifest["cover"]["measured_miss_per_run"]]
    assert len(misses) == 2 and misses[-1] < misses[0]
    assert set(manifest["path_coverage"]) == {"circle_real", "square_real"}
    steps = np.diff(frame["t"].to_numpy())
    assert np.all(np.isclose(steps[steps > 0].min(), 0.2, atol=1e-6))
