"""Each defect of the emulated real robot (backend=dart_real) on its own moves the tip
away from the ideal robot's on a short run of the same motor commands (issue 27, item 5):
the error against the defect-free tip grows from 0 with the defect switched on."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from omegaconf import OmegaConf

from himpc_cli.backends.config import NoiseConfig
from himpc_cli.backends.dart import DartBackend
from himpc_cli.backends.defects import DefectsConfig
from himpc_cli.config.schema import CollectStageConfig
from himpc_cli.hydra_bridge import compose_config, split_hydra
from himpc_cli.robot.model import RobotModel

OFF = dict(
    backlash=[0.0] * 5,
    hysteresis=[0.0] * 5,
    position_lag=0.0,
    position_deadband=[0.0] * 5,
    home_offset_std=[0.0] * 5,
    tracker_rate=0.0,
)
"""Every defect at 0 (the ideal DART robot's physics)."""
DEFECTS = {
    "backlash": dict(backlash=[0.0, 0.6, 0.6, 0.6, 0.6]),
    "hysteresis": dict(hysteresis=[0.0, 0.4, 0.4, 0.4, 0.4]),
    "lag and deadband": dict(position_lag=0.03, position_deadband=[0.0, 0.1, 0.1, 0.1, 0.1]),
    "homing offset": dict(home_offset_std=[0.0, 0.3, 0.3, 0.3, 0.3]),
}
"""One defect at the real robot's size (backend=dart_real) each."""
PERIOD = 0.05
"""Control period of the short run [s] (shorter than the tracker's 0.2 s frames)."""


@pytest.fixture(scope="module")
def real_cfg() -> CollectStageConfig:
    job, _ = split_hydra(
        compose_config("collect", ["robot=micro_iges_real", "collection=real", "backend=dart_real"])
    )
    return OmegaConf.to_object(job)


def commands() -> np.ndarray:
    """A short back-and-forth motion of every motor [rad] (40, 4): 2 s, reversals."""
    t = np.arange(1, 41) * PERIOD
    amplitude = np.array([0.5, 1.0, 1.0, 1.5])
    return amplitude * np.sin(2 * np.pi * t[:, None] / 1.0 + np.array([0.0, 0.5, 1.0, 1.5]))


def run(cfg: CollectStageConfig, defects: dict, tip_std: float = 0.0) -> tuple[np.ndarray, ...]:
    """(true tips, measured tips) [m] (40, 3) of the short run with ``defects``."""
    backend = DartBackend(
        RobotModel(cfg.robot),
        dataclasses.replace(
            cfg.backend, defects=dataclasses.replace(DefectsConfig(), **{**OFF, **defects})
        ),
        NoiseConfig(tip_position_std=tip_std, motor_torque_std=0.0),
        0,
    )
    try:
        backend.reset()
        obs = [backend.step(command, PERIOD) for command in commands()]
    finally:
        backend.close()
    return np.array([o.tip_true for o in obs]), np.array([o.tip for o in obs])


@pytest.mark.parametrize("name", list(DEFECTS))
def test_each_defect_moves_the_tip_from_the_ideal_robots(real_cfg, name: str) -> None:
    ideal, _ = run(real_cfg, {})
    again, _ = run(real_cfg, {})
    np.testing.assert_allclose(again, ideal, atol=1e-9)  # the reference run repeats
    tips, _ = run(real_cfg, DEFECTS[name])
    error = np.linalg.norm(tips - ideal, axis=1)
    assert error.mean() > 2e-5, f"{name}: mean {error.mean() * 1e3:.3f} mm"


def test_the_5_hz_tracker_and_its_noise_move_the_reading_from_the_tip(real_cfg) -> None:
    exact_true, exact = run(real_cfg, {})
    np.testing.assert_array_equal(exact, exact_true)  # no defect, no noise: the true tip
    held_true, held = run(real_cfg, {"tracker_rate": 5.0})
    np.testing.assert_allclose(held_true, exact_true, atol=1e-9)  # the robot is the same
    lag = np.linalg.norm(held - held_true, axis=1)
    assert lag.mean() > 1e-4 and np.count_nonzero(lag < 1e-12) == len(lag) // 4
    noisy_true, noisy = run(real_cfg, {}, tip_std=3e-4)
    spread = np.std(noisy - noisy_true, axis=0)
    np.testing.assert_allclose(spread, 3e-4, rtol=0.5)
