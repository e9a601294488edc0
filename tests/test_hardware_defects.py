"""The real robot's defects through the CANopen emulator (``backend=hardware
backend.emulate=true backend.defects.enabled=true``): the emulated drives and tracker
play exactly the ``dart_real`` robot, the tracker at its 5 Hz rate, and the host passes
the last frame on for at most ``tracker.max_frame_age``."""

from __future__ import annotations

import os
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from omegaconf import OmegaConf
from test_hardware import read_log

from himpc_cli.backends.dart import DartBackend
from himpc_cli.backends.defects import DefectsConfig
from himpc_cli.backends.factory import make_backend
from himpc_cli.hardware.backend import HardwareBackend, HardwareFault
from himpc_cli.hydra_bridge import compose_config, split_hydra
from himpc_cli.robot.model import RobotModel

REAL = ["robot=micro_iges_real", "collection=real", "noise=real"]
COMMANDS = [np.array([1.0, -0.5, 0.3, 0.2]) * 0.05 * k for k in range(1, 13)] + [
    np.array([0.6, -0.2, 0.1, 0.1]) - 0.04 * k for k in range(12)
]
"""Motor commands [rad]: out and back again, so that the play and the lag reverse."""


def composed(*overrides: str) -> Any:
    job, _ = split_hydra(compose_config("collect", [*REAL, *overrides]))
    return OmegaConf.to_object(job)


@pytest.fixture
def hardware(tmp_path: Path) -> Iterator[Any]:
    """Factory of emulated real-robot hardware backends with the defects on (own virtual
    channel each); closes them at the end."""
    made: list[HardwareBackend] = []

    def make(*overrides: str) -> tuple[HardwareBackend, Any]:
        cfg = composed(
            "backend=hardware",
            "backend.emulate=true",
            "backend.defects.enabled=true",
            f"backend.log_dir={tmp_path}",
            f"backend.bus.channel=defects-{os.getpid()}-{len(made)}",
            "backend.drives.heartbeat_timeout=2.0",  # not under test: load-proof
            *overrides,
        )
        backend = make_backend(cfg.backend, RobotModel(cfg.robot), cfg.noise, 0)
        made.append(backend)
        return backend, cfg

    yield make
    for backend in made:
        backend.close()


def test_hardware_defaults_off_and_dart_real_sizes():
    ideal = composed("backend=hardware").backend
    assert ideal.defects == DefectsConfig(enabled=False)
    on = composed("backend=hardware", "backend.defects.enabled=true").backend
    assert on.defects == composed("backend=dart_real").backend.defects == DefectsConfig()


def test_emulated_drives_and_tracker_play_the_dart_real_robot(hardware):
    backend, cfg = hardware()
    robot = RobotModel(cfg.robot)
    reference = DartBackend(robot, composed("backend=dart_real").backend, cfg.noise, 0)
    backend.reset()
    for _ in range(2):  # the host's reset: two 0.1 s periods at θ = 0
        reference.step(np.zeros(4), 0.1)
    count = float(np.max(backend.units.rad_per_count))
    torque = float(np.max(backend.units.newton_metre_per_unit))
    for command in COMMANDS:
        obs, ref = backend.step(command, 0.2), reference.step(command, 0.2)
        np.testing.assert_allclose(obs.theta, ref.theta, atol=count)  # encoder: motor side
        np.testing.assert_allclose(obs.theta_dot, ref.theta_dot, atol=count / 0.2 + 1e-9)
        np.testing.assert_allclose(obs.tau, ref.tau, atol=torque)
        np.testing.assert_allclose(obs.tip, ref.tip, atol=1e-7)  # 0.1 µm tracker units
        # same homing offset and physics; the commands differ by their rounding to counts
        np.testing.assert_allclose(
            backend.emulator.dart.observe().tip_true, ref.tip_true, atol=1e-6
        )
    # the defects act: the motors stop short of the commands (deadband), and the play,
    # the lag and the homing offset move the tip away from the ideal robot's
    assert np.max(np.abs(obs.theta - COMMANDS[-1])) > 0.05
    ideal_tip = robot.true.tip_positions(COMMANDS[-1][None])[0]
    assert np.linalg.norm(ref.tip_true - ideal_tip) > 0.25e-3  # 0.5 mm; ideal: < 1 µm


def test_slow_tracker_frames_are_held_up_to_their_age(hardware):
    backend, _ = hardware()
    tips, frames = [backend.reset().tip], [backend.emulator.dart.tip_frames]
    for k in range(1, 9):
        obs = backend.step(np.full(4, 0.02 * k), 0.1)  # 10 Hz control, 5 Hz tracker
        tips.append(obs.tip)
        frames.append(backend.emulator.dart.tip_frames)
    assert np.count_nonzero(np.diff(frames)) == 4  # a new frame every other period
    for k in range(1, 9):  # held exactly while the tracker has no new frame
        assert np.array_equal(tips[k], tips[k - 1]) == (frames[k] == frames[k - 1])
    backend.close()
    messages, _ = read_log(backend.log.path)
    runs = [c for c in messages["/hw/cycle"] if c["phase"] == "run"]
    statuses = [c["tracker_status"] for c in runs]
    assert statuses.count("no_new_frame") == 4 and statuses.count("ok") == 4
    assert all(c["tip"] is not None and None not in c["tip"] for c in runs)

    strict, _ = hardware("backend.tracker.max_frame_age=0.0")
    strict.reset()
    with pytest.raises(HardwareFault, match="no new frame for 0.1 s .*max_frame_age 0 s"):
        strict.step(np.full(4, 0.02), 0.1)


@pytest.mark.parametrize(
    "experiment, kind, defects",
    [
        ("real", "hardware", True),
        ("real_smoke", "hardware", True),
        ("real_dir", "hardware", True),
        ("real_dart", "dart", True),
    ],
)
def test_real_experiments_compose_on_their_backend(experiment, kind, defects):
    """experiment=real runs IV-B through the CANopen emulator with the defects (real_dart
    on the DART backend directly): its collect and track overrides compose to that."""
    from himpc_cli.stages.reproduce import compose_stage

    job, _ = split_hydra(compose_config("reproduce", [f"experiment={experiment}"]))
    study = OmegaConf.to_object(job).experiment
    collect = OmegaConf.to_object(compose_stage("collect", study.collect))
    track = OmegaConf.to_object(
        compose_stage(
            "track", [*study.track, "controller=himpc_real", "path=circle_real", "model=md-x"]
        )
    )
    for backend in (collect.backend, track.backend):
        assert backend.kind == kind and backend.defects.enabled is defects
        assert getattr(backend, "emulate", True)
    assert track.backend.defects.session == 1 and collect.backend.defects.session == 0
    bnn = OmegaConf.to_object(compose_stage("train_bnn", [*study.train_bnn, "dataset=ds-x"]))
    assert any("theta_dir" in p for p in bnn.bnn.kinematic.inputs) == (experiment == "real_dir")
