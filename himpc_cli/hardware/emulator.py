"""The hardware emulator: CiA 402 drives and the EM tracker as CANopen nodes on a bus,
backed by the DART model of the robot (``DartBackend``, built from the ``robot`` config
and the DART fields of ``backend``; whatever physics and defects that backend has, the
emulated hardware has).

Each drive is a ``canopen.LocalNode`` with the dictionary of ``od.drive_dictionary``: the
CiA 402 power state machine driven by the controlword (over SDO or RPDO), modes pp and
csp, the PDO mapping the host configures (re-read from the node's own dictionary when it
is started), a heartbeat producer (0x1017), EMCY. The robot runs in lock-step with the
SYNC: every SYNC latches the targets, runs one interpolation period (0x60C2) of the DART
model and transmits every started node's TPDOs with the values at the period's end, so
the emulator runs as fast as the host sends SYNCs. A drive that is not in Operation
Enabled holds the position at which it left it. The tracker node sends the DART tip
(noise included) with a frame number, a time stamp and a status.

The real robot's defects (``backend.defects``, the model of ``backend=dart_real`` in
``backends/defects.py``, reused through the DART backend, off by default): the drives
then report the motor-side encoder θ_m of the drive's inexact position loop behind the
backlash and hysteresis, the joints follow the tendon side, the robot starts at the
session's homing offset, and the tracker node takes a new frame (new frame number and
time stamp) only at ``defects.tracker_rate``, repeating the last one on the SYNCs in
between, as a 5 Hz tracker polled faster would.

Faults (``FaultsConfig``) are injected at emulated times: a silent drive (stops its
heartbeat and answers nothing), an EMCY (the drive enters FAULT), a tracker dropout or
an out-of-volume tip, and one late reply (a drive's TPDOs of one SYNC, and the tracker
frame after them, held back by ``late_by`` seconds of wall time while its heartbeat goes
on: a slow host or bus, not a dead drive).
"""

from __future__ import annotations

import math
import threading
import time
from typing import Any

import numpy as np

from himpc_cli.backends.base import CommandRejected
from himpc_cli.backends.config import NoiseConfig
from himpc_cli.hardware import od as odefs
from himpc_cli.hardware.config import HardwareBackendConfig
from himpc_cli.hardware.units import DriveUnits, check_drives, node_ids
from himpc_cli.robot.model import RobotModel

NOT_READY, DISABLED, READY, SWITCHED_ON, ENABLED, QUICK_STOP, FAULT = (
    "NOT READY TO SWITCH ON",
    "SWITCH ON DISABLED",
    "READY TO SWITCH ON",
    "SWITCHED ON",
    "OPERATION ENABLED",
    "QUICK STOP ACTIVE",
    "FAULT",
)
STATUSWORD = {
    NOT_READY: 0x0000,
    DISABLED: 0x0040,
    READY: 0x0031,
    SWITCHED_ON: 0x0033,
    ENABLED: 0x0037,
    QUICK_STOP: 0x0017,
    FAULT: 0x0008,
}
"""CiA 402 statusword per state (bit 4 voltage enabled where powered, bit 5 quick stop
inactive), before the remote (bit 9) and mode bits are added."""
SW_REMOTE, SW_TARGET_REACHED, SW_SETPOINT_ACK = 0x0200, 0x0400, 0x1000
EMCY_REFERENCE_LIMIT = 0x8612
"""EMCY code of a target beyond the drive's position or velocity limit."""
NOTIFIER_CYCLE = 0.05
"""Receive timeout of the bus listener thread [s]: bounds the time to leave the bus."""


def next_state(state: str, controlword: int, previous: int) -> str:
    """The CiA 402 power state after a controlword write (device control commands)."""
    if state == FAULT:
        return DISABLED if controlword & 0x80 and not previous & 0x80 else FAULT
    if not controlword & 0x02:  # disable voltage
        return DISABLED if state != NOT_READY else state
    if not controlword & 0x04:  # quick stop
        return QUICK_STOP if state in (ENABLED, QUICK_STOP) else DISABLED
    low = controlword & 0x0F
    if state == QUICK_STOP:
        return ENABLED if low == 0x0F else QUICK_STOP
    if low in (0x06, 0x0E):  # shutdown
        return READY if state in (DISABLED, SWITCHED_ON, ENABLED) else state
    if low == 0x07:  # switch on / disable operation
        return SWITCHED_ON if state in (READY, ENABLED) else state
    if low == 0x0F:  # enable operation (switch on + enable from Ready, as drives allow)
        return ENABLED if state in (SWITCHED_ON, ENABLED, READY) else state
    return state


class EmulatedDrive:
    """One CiA 402 drive node. Positions in counts; the robot calls ``cycle_target`` and
    ``publish`` on every SYNC."""

    def __init__(self, node_id: int, rated_torque: float, profile_velocity: int) -> None:
        import canopen

        self.node = canopen.LocalNode(node_id, odefs.drive_dictionary(node_id))
        self.node_id = node_id
        self.state = DISABLED  # boot: transitions 0 and 1 are automatic
        self.controlword = 0
        self.silent = False
        self.target = 0
        self.hold = 0
        self.setpoint = 0
        self.setpoint_ack = False
        self.position = 0
        self.node.data_store.setdefault(0x6076, {})[0] = self.node.object_dictionary[
            0x6076
        ].encode_raw(int(round(rated_torque * 1e3)))
        self._store(0x6081, profile_velocity)
        self._store(0x6041, self.statusword())
        self.node.add_write_callback(self._on_write)
        for pdo in self.node.rpdo.map.values():
            pdo.add_callback(self._on_rpdo)

    def _store(self, index: int, value: int, subindex: int = 0) -> None:
        obj = self.node.object_dictionary[index]
        if subindex:
            obj = obj[subindex]
        self.node.data_store.setdefault(index, {})[subindex] = obj.encode_raw(int(value))

    def value(self, index: int, subindex: int = 0) -> int:
        """The current value of an object (stored or default)."""
        obj = self.node.object_dictionary[index]
        if subindex or not hasattr(obj, "decode_raw"):
            obj = obj[subindex]
        return obj.decode_raw(self.node.get_data(index, subindex))

    def statusword(self) -> int:
        """Statusword of the current state, mode and set-point handshake."""
        word = STATUSWORD[self.state] | SW_REMOTE
        if self.state == ENABLED and self.target == self.position:
            word |= SW_TARGET_REACHED
        if self.setpoint_ack:
            word |= SW_SETPOINT_ACK
        return word

    def _on_write(self, index: int, subindex: int, od: Any, data: bytes) -> None:
        if index == 0x6040:
            word = od.decode_raw(data)
            was = self.state
            self.state = next_state(self.state, word, self.controlword)
            if self.state == ENABLED and was != ENABLED:
                self.target = self.setpoint = self.hold
            if was == ENABLED and self.state != ENABLED:
                self.hold = self.position
            if self.value(0x6060) == odefs.MODE_PP and self.state == ENABLED:
                if word & 0x10 and not self.controlword & 0x10:
                    self.setpoint, self.setpoint_ack = self.value(0x607A), True
                elif not word & 0x10:
                    self.setpoint_ack = False
            self.controlword = word
            if self.state == FAULT:
                self._store(0x1001, 1)
        elif index == 0x6060:
            self._store(0x6061, od.decode_raw(data))
        elif index == 0x607A and self.value(0x6060) == odefs.MODE_CSP:
            self.setpoint = od.decode_raw(data)
        self._store(0x6041, self.statusword())

    def _on_rpdo(self, pdo: Any) -> None:
        if self.silent:
            return
        for var in pdo:  # target first, so a new pp set-point latches the new target
            if var.index != 0x6040:
                self.node.set_data(var.index, var.subindex, var.get_data())
        for var in pdo:
            if var.index == 0x6040:
                self.node.set_data(var.index, var.subindex, var.get_data())

    def on_started(self) -> None:
        """NMT start: take the PDO mapping the host wrote into the dictionary."""
        self.node.rpdo.read()
        self.node.tpdo.read()

    def cycle_target(self, period: float) -> int:
        """The position [counts] this drive moves to over the coming period."""
        if self.state != ENABLED:
            return self.hold
        if self.value(0x6060) == odefs.MODE_PP:
            step = self.value(0x6081) * period
            self.target = int(self.position + np.clip(self.setpoint - self.position, -step, step))
        else:
            self.target = self.setpoint
        return self.target

    def fault(self, code: int) -> None:
        """Enter FAULT and signal ``code`` by EMCY."""
        if self.state == ENABLED:
            self.hold = self.position
        self.state = FAULT
        self._store(0x603F, code)
        self._store(0x1001, 1)
        self._store(0x6041, self.statusword())
        self.node.emcy.send(code, register=1)

    def go_silent(self) -> None:
        """Stop answering: heartbeat off, SDO server unsubscribed, no PDOs."""
        self.silent = True
        self.node.nmt.stop_heartbeat()
        self.node.network.unsubscribe(self.node.sdo.rx_cobid, self.node.sdo.on_request)

    def publish(self, position: int, velocity: int, torque: int, send: bool = True) -> None:
        """Store the actual values and, when started (and ``send``), transmit every
        enabled TPDO."""
        self.position = position
        self._store(0x6064, position)
        self._store(0x606C, velocity)
        self._store(0x6077, torque)
        self._store(0x6041, self.statusword())
        if send:
            self.transmit()

    def transmit(self) -> None:
        """Send the TPDOs with the stored values (nothing when silent or not started)."""
        if self.silent or self.node.nmt.state != "OPERATIONAL":
            return
        transmit_tpdos(self.node)


def transmit_tpdos(node: Any) -> None:
    """Fill every enabled TPDO of a local node from its dictionary and send it."""
    for pdo in node.tpdo.map.values():
        if pdo.enabled and pdo.map:
            for var in pdo:
                var.set_data(node.get_data(var.index, var.subindex))
            pdo.transmit()


def period_from_interpolation(value: int, index: int) -> float:
    """0x60C2 (value, power-of-ten index) → seconds."""
    return value * 10.0**index


class EmulatedRobot:
    """The drives and the tracker node on one CANopen network, stepping a DART model."""

    def __init__(
        self, robot: RobotModel, cfg: HardwareBackendConfig, noise: NoiseConfig, seed: int
    ) -> None:
        from himpc_cli.backends.dart import DartBackend

        check_drives(cfg.drives)
        self.robot = robot
        self.cfg = cfg
        self.units = DriveUnits.from_config(cfg.drives, robot)
        self.node_ids = node_ids(cfg.drives, robot.n_motors)
        self.tip_std = float(noise.tip_position_std)
        self.dart = DartBackend(robot, cfg, noise, seed)
        self.last = self.dart.observe()  # the constructor reset it: homed once per session
        self.time = 0.0
        self.frame_number = 0
        self.cycles = 0
        self._lock = threading.Lock()
        self._network: Any = None
        self._volume = (
            np.asarray(cfg.tracker.volume_min, float),
            np.asarray(cfg.tracker.volume_max, float),
        )
        velocity_counts = robot.velocity_bounds / self.units.rad_per_count
        self.drives = [
            EmulatedDrive(nid, float(rated), int(vel))
            for nid, rated, vel in zip(
                self.node_ids, self.units.rated_torque, velocity_counts, strict=True
            )
        ]
        self._publish_drives()
        for drive in self.drives:
            drive.hold = drive.setpoint = drive.position  # hold where the robot starts
        import canopen

        self.tracker = canopen.LocalNode(
            cfg.tracker.node_id, odefs.tracker_dictionary(cfg.tracker.node_id)
        )
        self.errors: list[str] = []
        self._late_done = False

    @property
    def nodes(self) -> list[Any]:
        """Every local node: the drives, then the tracker."""
        return [d.node for d in self.drives] + [self.tracker]

    def start(self, network: Any = None) -> EmulatedRobot:
        """Connect to the configured bus (or join ``network``) and boot every node into
        PRE-OPERATIONAL (boot-up message)."""
        import canopen

        if network is None:
            network = canopen.Network()
            network.NOTIFIER_CYCLE = NOTIFIER_CYCLE
            bus = self.cfg.bus
            network.connect(**bus.kwargs())
        self._network = network
        for node in self.nodes:
            network.add_node(node)
        network.subscribe(0x80, self._on_sync)
        network.subscribe(0, self._on_nmt)
        for node in self.nodes:
            node.nmt.state = "PRE-OPERATIONAL"
            network.send_message(0x700 + node.id, bytes([0]))
        return self

    def _on_nmt(self, _can_id: int, data: bytes, timestamp: float) -> None:
        if len(data) < 2 or data[0] != 1:
            return
        for drive in self.drives:
            if data[1] in (0, drive.node_id) and not drive.silent:
                drive.on_started()
        if data[1] in (0, self.tracker.id):
            self.tracker.tpdo.read()

    def _publish_drives(self, late: int | None = None) -> None:
        """Every drive's actual values, its TPDOs sent at once except those of ``late``
        (sent after ``faults.late_by`` seconds)."""
        obs = self.last
        positions = self.units.to_counts(obs.theta)
        velocities = self.units.to_counts(obs.theta_dot)
        torques = self.units.torque_to_units(obs.tau)
        for k, drive in enumerate(self.drives):
            drive.publish(int(positions[k]), int(velocities[k]), int(torques[k]), send=k != late)
        if late is not None:
            time.sleep(max(0.0, float(self.cfg.faults.late_by)))
            self.drives[late].transmit()

    def _late_drive(self) -> int | None:
        """The drive whose reply to this SYNC comes late (``faults.late_*``, once)."""
        faults = self.cfg.faults
        if (
            self._late_done
            or faults.late_motor is None
            or faults.late_at is None
            or self.time < faults.late_at
        ):
            return None
        self._late_done = True
        return int(faults.late_motor)

    def _inject_faults(self) -> None:
        faults = self.cfg.faults
        if (
            faults.silent_motor is not None
            and faults.silent_at is not None
            and self.time >= faults.silent_at
            and not self.drives[faults.silent_motor].silent
        ):
            self.drives[faults.silent_motor].go_silent()
        if (
            faults.emcy_motor is not None
            and faults.emcy_at is not None
            and self.time >= faults.emcy_at
        ):
            drive = self.drives[faults.emcy_motor]
            if drive.state != FAULT:
                drive.fault(int(faults.emcy_code))

    def _period(self) -> float:
        periods = {
            period_from_interpolation(d.value(0x60C2, 1), d.value(0x60C2, 2))
            for d in self.drives
            if not d.silent
        }
        return max(periods) if periods else 0.0

    def _on_sync(self, _can_id: int, data: bytes, timestamp: float) -> None:
        with self._lock:
            try:
                self._cycle()
            except Exception as exc:  # keep the bus thread alive; the host sees no TPDOs
                self.errors.append(f"{type(exc).__name__}: {exc}")

    def _cycle(self) -> None:
        self._inject_faults()
        period = self._period()
        if not period > 0.0:
            return  # no interpolation period set yet: nothing to run
        targets = np.array([d.cycle_target(period) for d in self.drives], dtype=float)
        theta = self.units.from_counts(targets)
        bounds, vbounds = self.robot.position_bounds, self.robot.velocity_bounds
        previous = self.dart.command
        for k, drive in enumerate(self.drives):
            speed = abs(theta[k] - previous[k]) / period
            if abs(theta[k]) > bounds[k] or speed > vbounds[k] * (1.0 + 1e-6):
                drive.fault(EMCY_REFERENCE_LIMIT)
                theta[k] = previous[k]
        try:
            self.last = self.dart.step(theta, period)
        except CommandRejected:
            self.last = self.dart.step(previous, period)
        self.time += period
        self.cycles += 1
        self._publish_drives(self._late_drive())
        self._publish_tracker()

    def _publish_tracker(self) -> None:
        faults = self.cfg.faults
        tip = np.asarray(self.last.tip, float)
        status = odefs.TRACKER_OK
        low, high = self._volume
        if not (np.all(np.isfinite(tip)) and np.all(tip >= low) and np.all(tip <= high)):
            status = odefs.TRACKER_OUT_OF_VOLUME
        if (
            faults.tracker_out_of_volume_at is not None
            and self.time >= faults.tracker_out_of_volume_at
        ):
            status = odefs.TRACKER_OUT_OF_VOLUME
        if faults.tracker_dropout_at is not None and self.time >= faults.tracker_dropout_at:
            status = odefs.TRACKER_MISSING
        self.frame_number = self.dart.tip_frames % 65536  # a new number per tracker frame
        store = self.tracker.data_store
        od = self.tracker.object_dictionary
        raw = np.rint(np.nan_to_num(tip) / odefs.TRACKER_POSITION_UNIT).astype(np.int64)
        if status != odefs.TRACKER_OK:
            raw[:] = 0
        for sub in range(3):
            store.setdefault(0x2000, {})[sub + 1] = od[0x2000][sub + 1].encode_raw(int(raw[sub]))
        values = {
            0x2001: status,
            0x2004: self.frame_number,
            0x2003: int(round(self.dart.tip_frame_time * 1e6)) % (1 << 32),
            0x2002: int(round(self.tip_std / odefs.TRACKER_QUALITY_UNIT)),
        }
        for index, value in values.items():
            store.setdefault(index, {})[0] = od[index].encode_raw(value)
        if self.tracker.nmt.state == "OPERATIONAL":
            transmit_tpdos(self.tracker)

    def drive_states(self) -> list[str]:
        """The CiA 402 state of every drive, in motor order."""
        return [d.state for d in self.drives]

    def close(self) -> None:
        """Stop heartbeats, leave the bus (if the emulator opened it) and free DART."""
        network, self._network = self._network, None
        if network is not None:
            for node in self.nodes:
                node.nmt.stop_heartbeat()
            network.unsubscribe(0x80, self._on_sync)
            network.disconnect()
        self.dart.close()


def interpolation_period(period: float) -> tuple[int, int]:
    """Seconds → 0x60C2 (value 1-255, power-of-ten index), exact to 1e-9 s."""
    for index in (-3, -4, -5, -6, -2, -1, 0):
        value = round(period / 10.0**index)
        if 1 <= value <= 255 and math.isclose(value * 10.0**index, period, abs_tol=1e-9):
            return int(value), index
    raise ValueError(
        f"control period {period!r} s cannot be written to 0x60C2 (value 1-255 × 10^index)"
    )
