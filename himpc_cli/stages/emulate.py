"""The ``emulate`` stage: play the robot's drives and tracker as CANopen nodes on a bus.

Runs the emulator (``hardware/emulator.py``) on ``backend.bus`` until Ctrl-C (or for
``duration`` seconds) so that ``himpc collect/track backend=hardware`` in another process
can drive it over a bus that crosses processes: python-can's ``udp_multicast`` (loopback
multicast, no kernel module; the channel is a group address, ``bus.options.port`` its UDP
port), socketcan ``vcan0``, or a real bus. python-can's
``virtual`` interface only connects buses inside one process: there, use
``backend.emulate=true`` instead, which starts the same emulator in the stage's process.
Writes nothing to the store.
"""

from __future__ import annotations

import time

from omegaconf import DictConfig, OmegaConf

from himpc_cli.errors import UserError
from himpc_cli.hardware.config import HardwareBackendConfig
from himpc_cli.hardware.emulator import EmulatedRobot
from himpc_cli.robot.model import RobotModel


def run_emulate(cfg: DictConfig, store: object = None) -> str:
    """Emulate until Ctrl-C or ``cfg.duration`` [s]; returns a one-line summary."""
    backend = OmegaConf.to_object(cfg.backend)
    if not isinstance(backend, HardwareBackendConfig):
        raise UserError(
            "backend: himpc emulate needs backend=hardware (the bus, node ids and "
            "unit factors it emulates)"
        )
    if cfg.duration is not None and not cfg.duration > 0:
        raise UserError(
            f"duration: must be a positive number of seconds or null, got {cfg.duration!r}"
        )
    robot = RobotModel(OmegaConf.to_object(cfg.robot))
    emulator = EmulatedRobot(robot, backend, OmegaConf.to_object(cfg.noise), int(cfg.seed))
    bus = backend.bus
    try:
        emulator.start()
    except Exception as exc:  # python-can raises interface-specific errors here
        emulator.close()
        raise UserError(
            f"backend.bus: cannot open {bus.interface} channel '{bus.channel}': {exc}"
        ) from None
    print(
        f"emulating {robot.n_motors} CiA 402 drives (node ids {emulator.node_ids}) and the "
        f"tracker (node {backend.tracker.node_id}) of {robot.cfg.name} on "
        f"{bus.interface}/{bus.channel}; Ctrl-C stops",
        flush=True,
    )
    try:
        end = None if cfg.duration is None else time.monotonic() + float(cfg.duration)
        while end is None or time.monotonic() < end:
            time.sleep(0.05 if end is None else max(0.0, min(0.05, end - time.monotonic())))
    finally:
        cycles, elapsed = emulator.cycles, emulator.time
        errors = list(emulator.errors)
        emulator.close()
    if errors:
        raise UserError(f"emulator: {errors[0]}")
    summary = f"emulated {cycles} SYNC cycles ({elapsed:.3f} s of robot time)"
    print(summary)
    return summary
