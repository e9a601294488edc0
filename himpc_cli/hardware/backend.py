"""``backend=hardware``: the robot's CiA 402 drives over CANopen and its EM tracker,
behind the ``Backend`` protocol, so every stage runs on it unchanged.

Bring-up (per drive, in motor order): wait for it to answer an SDO (device type must be
CiA 402), check its rated torque against the config, write its heartbeat time, map
RPDO1 = controlword + target position and TPDO1 = statusword + position actual, TPDO2 =
velocity actual + torque actual (all SYNC-driven), set the mode (csp or pp, profile
velocity = the velocity bound), set the target to the actual position, walk the CiA 402
state machine to Operation Enabled (``canopen.BaseNode402``, over SDO) and start the node.

One control period (``step``): the command is checked against the position and velocity
bounds BEFORE anything is sent (``CommandRejected``), converted to counts and sent by
RPDO (pp: a new set-point edge), then (in real time: at the period's boundary) one SYNC;
every drive's TPDOs and the tracker frame are due within ``pdo_timeout``. What arrives
is the observation at the period's end: θ, θ̇, τ converted to SI, the tip from the
tracker. There is no ground truth on hardware: ``tip_true``/``tau_true`` are the
measured values.

A slow host or bus is told from a dead drive by two rules:

* late replies: a step never returns a reply older than its own SYNC. Replies that come
  after ``pdo_timeout`` are late: the step waits on for them, up to
  ``pdo_miss_limit`` × ``pdo_timeout`` after the SYNC, and the session log records a
  ``late_pdo`` warning (which drives, how late); a drive with no reply by then is
  silent (a fault). ``pdo_miss_limit: 1`` makes any late reply a fault.
* heartbeats: a drive is dead when its own heartbeat is older than
  ``heartbeat_timeout`` (the monitor thread, between steps too). The age counts only
  time the host ran: when the monitor itself wakes more than ``heartbeat_period`` late
  (the host stalled, so heartbeats queued during the stall are still unread), the ages
  start again from that moment and the log records a ``host_stall`` warning.

A drive that stops sending (no heartbeat, no TPDO) is therefore stopped within
``heartbeat_timeout`` or ``pdo_miss_limit`` × ``pdo_timeout``, whichever comes first.

Safety: a monitor thread watches the heartbeats and EMCYs; a silent drive (the rules
above), an EMCY, a drive out of Operation Enabled, a missing or out-of-volume tracker
frame, Ctrl-C or SIGTERM stop the run: quick stop to every drive at once (RPDO
controlword 0x0002 holding the last target, then a SYNC that applies it), the reason in
the session log, and ``HardwareFault`` (a one-line ``UserError`` naming the session
log) or ``KeyboardInterrupt`` from the next backend call.

The session log (``sessionlog.py``) goes to ``backend.log_dir``, else to the folder the
stage names (``log_dir`` argument: ``<paths.root>/logs/<stage>-<UTC time>-<pid>/``,
``session_log_dir``), else to ``himpc_hardware_logs`` in the system temp directory; it
is never removed.
"""

from __future__ import annotations

import logging
import os
import signal
import tempfile
import threading
import time
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np

from himpc_cli.backends.base import CommandRejected, Observation, check_command
from himpc_cli.backends.config import NoiseConfig
from himpc_cli.errors import Terminated, UserError
from himpc_cli.hardware import od as odefs
from himpc_cli.hardware.config import HardwareBackendConfig
from himpc_cli.hardware.emulator import NOTIFIER_CYCLE, EmulatedRobot, interpolation_period
from himpc_cli.hardware.sessionlog import SessionLog
from himpc_cli.hardware.tracker import (
    NO_NEW_FRAME,
    CanTracker,
    NDITracker,
    Tracker,
    TrackerFrame,
)
from himpc_cli.hardware.units import DriveUnits, check_drives, node_ids
from himpc_cli.robot.model import RobotModel

CW_ENABLE, CW_QUICK_STOP, CW_SWITCHED_ON = 0x000F, 0x0002, 0x0007
CW_NEW_SETPOINT, CW_CHANGE_IMMEDIATELY = 0x0010, 0x0020
SW_FAULT_MASK, SW_ENABLED_MASK, SW_ENABLED = 0x0008, 0x006F, 0x0027
_session_counter = 0


class HardwareFault(UserError):
    """The run stopped on a hardware fault (after a quick stop to every drive)."""

    fault_kind = "hardware_fault"
    """The kind a tracking run's ``fault`` record names (``tracking/loop.py``)."""


def _session_stem() -> str:
    global _session_counter
    _session_counter += 1
    stamp = datetime.now(UTC).strftime("%Y%m%dT%H%M%S")
    return f"hw-{stamp}-{os.getpid()}-{_session_counter}"


LOGS = "logs"
"""Folder under the store root holding the session-log folders of the stages."""


def session_log_dir(root: Path, stage: str) -> Path:
    """``<root>/logs/<stage>-<UTC time>-<pid>/``: where a stage's hardware sessions log
    when ``backend.log_dir`` is null (created by the session that writes in it)."""
    stamp = datetime.now(UTC).strftime("%Y%m%dT%H%M%SZ")
    return Path(root) / LOGS / f"{stage}-{stamp}-{os.getpid()}"


def _default_log_dir() -> Path:
    return Path(tempfile.gettempdir()) / "himpc_hardware_logs"


class HardwareBackend:
    """The robot on a CAN bus (see the module docstring); ``emulate`` starts the emulator
    in-process on the same bus first. ``log_dir``: the session log's folder when
    ``cfg.log_dir`` is null (module docstring)."""

    def __init__(
        self,
        robot: RobotModel,
        cfg: HardwareBackendConfig,
        noise: NoiseConfig,
        seed: int,
        log_dir: Path | None = None,
    ) -> None:
        check_drives(cfg.drives)
        if cfg.tracker.kind not in ("emulated", "ndi"):
            raise UserError(
                f"backend.tracker.kind: must be 'emulated' or 'ndi', got '{cfg.tracker.kind}'"
            )
        if not cfg.tracker.max_frame_age >= 0.0:
            raise UserError(
                f"backend.tracker.max_frame_age: must be >= 0 s, got {cfg.tracker.max_frame_age!r}"
            )
        if not 0.0 < cfg.home_speed <= 1.0:
            raise UserError(f"backend.home_speed: must be in (0, 1], got {cfg.home_speed!r}")
        self.cfg = cfg
        self.robot = robot
        self.units = DriveUnits.from_config(cfg.drives, robot)
        self.node_ids = node_ids(cfg.drives, robot.n_motors)
        if cfg.tracker.kind == "emulated" and cfg.tracker.node_id in self.node_ids:
            raise UserError(f"backend.tracker.node_id: {cfg.tracker.node_id} is a drive's id")
        self.realtime = (not cfg.emulate) if cfg.realtime is None else bool(cfg.realtime)
        self._names = robot.motor_names
        self._lock = threading.RLock()
        self._fault: str | None = None
        self._signal: str | None = None
        self._closed = False
        self._time = 0.0
        self._period: float | None = None
        self._theta_cmd = np.zeros(robot.n_motors)
        self._counts_cmd = np.zeros(robot.n_motors, dtype=np.int64)
        self._heartbeats = [time.monotonic()] * robot.n_motors
        self._cycle_times: list[float] = []
        self._sync_times: list[float] = []
        self._next_sync: float | None = None
        self._last: Observation | None = None
        self._good_frame: TrackerFrame | None = None
        self._frame_age = 0.0
        self.emulator: EmulatedRobot | None = None
        self.network: Any = None
        self.tracker: Tracker | None = None
        self.drives: list[Any] = []
        self.quick_stop_latency: float | None = None
        self._late_cycles = 0
        self._late: list[int] = []
        folder = Path(cfg.log_dir) if cfg.log_dir else (log_dir or _default_log_dir())
        self.log = SessionLog(folder, _session_stem())
        self._old_handlers: dict[int, Any] = {}
        self._monitor_stop = threading.Event()
        self._wake = threading.Event()
        self._pending: str | None = None
        self.quick_stop_confirmed: float | None = None
        self._monitor: threading.Thread | None = None
        try:
            self._open(noise, seed)
        except UserError as exc:
            self.close()
            if isinstance(exc, HardwareFault):
                raise
            raise UserError(f"{exc}; log {self.log.path}") from None
        except BaseException:
            self.close()
            raise

    # ---- bring-up -------------------------------------------------------------------

    def _open(self, noise: NoiseConfig, seed: int) -> None:
        import can
        import canopen

        logging.getLogger("canopen").setLevel(logging.ERROR)  # its SDO-fallback warnings
        start = time.monotonic()
        bus = self.cfg.bus
        if self.cfg.emulate:
            self.emulator = EmulatedRobot(self.robot, self.cfg, noise, seed).start()
        self.network = canopen.Network()
        self.network.NOTIFIER_CYCLE = NOTIFIER_CYCLE
        try:
            self.network.connect(**bus.kwargs())
        except (can.CanError, OSError, ValueError, TypeError, ImportError) as exc:
            raise UserError(
                f"backend.bus: cannot open {bus.interface} channel '{bus.channel}': {exc}"
            ) from None
        for k, node_id in enumerate(self.node_ids):
            self.drives.append(self._bring_up(k, node_id))
        if self.cfg.tracker.kind == "emulated":
            self.tracker = CanTracker(self.network, self.cfg.tracker)
            self.tracker.node.nmt.state = "OPERATIONAL"
        else:
            self.tracker = NDITracker(self.cfg.tracker)
        self._start_monitor()
        self._install_signals()
        elapsed = time.monotonic() - start
        self.bring_up_time = elapsed
        self.log.event(
            0.0,
            "bring_up",
            f"{len(self.drives)} drives (node ids "
            f"{self.node_ids}) in Operation Enabled, mode {self.cfg.drives.mode}, "
            f"on {bus.interface}/{bus.channel} in {elapsed * 1e3:.1f} ms",
        )

    def _name(self, k: int) -> str:
        return f"drive node {self.node_ids[k]} (motor {k}, {self._names[k]})"

    def _bring_up(self, k: int, node_id: int) -> Any:
        from canopen import BaseNode402
        from canopen.sdo.exceptions import SdoError

        drives = self.cfg.drives
        node = BaseNode402(node_id, odefs.drive_dictionary(node_id))
        node.sdo.RESPONSE_TIMEOUT = drives.sdo_timeout
        node.sdo.MAX_RETRIES = 1  # one attempt: the bring-up loop retries until its deadline
        for attr in (
            "TIMEOUT_SWITCH_STATE_FINAL",
            "TIMEOUT_SWITCH_STATE_SINGLE",
            "TIMEOUT_SWITCH_OP_MODE",
        ):
            setattr(node, attr, drives.bringup_timeout)
        self.network.add_node(node)
        node.setup_402_state_machine(read_pdos=False)  # state machine over SDO in bring-up
        deadline = time.monotonic() + drives.bringup_timeout
        while True:
            try:
                device_type = node.sdo[0x1000].raw
                break
            except SdoError:
                if time.monotonic() > deadline:
                    raise UserError(
                        f"backend: {self._name(k)} does not answer on "
                        f"{self.cfg.bus.interface}/{self.cfg.bus.channel} "
                        f"(check backend.drives.node_ids and the bus)"
                    ) from None
        try:
            if device_type & 0xFFFF != 402:
                raise UserError(
                    f"backend: {self._name(k)} is not a CiA 402 drive (device "
                    f"type 0x{device_type:08X})"
                )
            rated = node.sdo[0x6076].raw * 1e-3
            expected = float(self.units.rated_torque[k])
            if not np.isclose(rated, expected, rtol=1e-3, atol=1e-6):
                raise UserError(
                    f"backend.drives.rated_torque: {self._name(k)} reports "
                    f"{rated:g} N·m (0x6076), the config says {expected:g} N·m"
                )
            node.sdo[0x1017].raw = int(round(drives.heartbeat_period * 1e3))
            node.nmt.add_heartbeat_callback(lambda _state, k=k: self._on_heartbeat(k))
            node.emcy.add_callback(lambda err, k=k: self._on_emcy(k, err))
            self._map_pdos(node)
            mode = odefs.MODE_CSP if drives.mode == "csp" else odefs.MODE_PP
            node.sdo[0x6060].raw = mode
            if node.sdo[0x6061].raw != mode:
                raise UserError(f"backend.drives.mode: {self._name(k)} refuses mode {drives.mode}")
            vbound = self.robot.velocity_bounds[k] / self.units.rad_per_count[k]
            node.sdo[0x6081].raw = int(np.ceil(vbound))
            actual = node.sdo[0x6064].raw
            node.sdo[0x607A].raw = actual
            self._counts_cmd[k] = actual
            self._theta_cmd[k] = self.units.from_counts(np.array([actual]))[0]
            node.state = "OPERATION ENABLED"
            node.nmt.state = "OPERATIONAL"
        except SdoError as exc:
            raise UserError(f"backend: bring-up of {self._name(k)} failed: {exc}") from None
        except RuntimeError as exc:  # BaseNode402's state-change timeout
            raise UserError(
                f"backend: {self._name(k)} did not reach Operation Enabled: {exc}"
            ) from None
        return node

    @staticmethod
    def _map_pdos(node: Any) -> None:
        node.rpdo.read()
        node.tpdo.read()
        for pdo in list(node.rpdo.map.values()) + list(node.tpdo.map.values()):
            pdo.clear()
            pdo.enabled = False
        rx = node.rpdo[1]
        rx.add_variable(0x6040)
        rx.add_variable(0x607A)
        tx1, tx2 = node.tpdo[1], node.tpdo[2]
        tx1.add_variable(0x6041)
        tx1.add_variable(0x6064)
        tx2.add_variable(0x606C)
        tx2.add_variable(0x6077)
        for pdo in (rx, tx1, tx2):
            pdo.trans_type = 1
            pdo.enabled = True
        node.rpdo.save()
        node.tpdo.save()
        node.tpdo_fresh = [False, False]
        tx1.add_callback(lambda _m, node=node: _mark(node, 0))
        tx2.add_callback(lambda _m, node=node: _mark(node, 1))

    # ---- safety ---------------------------------------------------------------------

    def _on_heartbeat(self, k: int) -> None:
        self._heartbeats[k] = time.monotonic()

    def _on_emcy(self, k: int, err: Any) -> None:
        # bus thread: the monitor trips (the quick stop waits for replies on this thread)
        if err.code & 0xFF00 and self._pending is None:
            self._pending = (
                f"EMCY from {self._name(k)}: code 0x{err.code:04X} "
                f"({err.get_desc() or 'no description'})"
            )
            self._wake.set()

    def _start_monitor(self) -> None:
        now = time.monotonic()
        self._heartbeats = [now] * len(self.drives)
        self._monitor = threading.Thread(target=self._watch, name="himpc-hw-monitor", daemon=True)
        self._monitor.start()

    def _watch(self) -> None:
        drives = self.cfg.drives
        timeout = drives.heartbeat_timeout
        previous = resumed = time.monotonic()
        while not self._monitor_stop.is_set():
            self._wake.wait(min(0.005, drives.heartbeat_period))
            self._wake.clear()
            if self._pending is not None:
                self._trip(self._pending)
            if self._signal is not None:
                self._trip(f"interrupted ({self._signal})", kind="interrupt")
            now = time.monotonic()
            if now - previous > drives.heartbeat_period and self._fault is None:
                resumed = now  # the host stalled: its unread heartbeats are no evidence
                self.log.event(
                    self._time,
                    "host_stall",
                    f"the safety monitor woke {(now - previous) * 1e3:.0f} ms "
                    f"late (a stalled host); heartbeat ages count from now",
                )
            previous = now
            for k, last in enumerate(self._heartbeats):
                age = now - max(last, resumed)
                if age > timeout:
                    self._trip(
                        f"{self._name(k)} silent: no heartbeat for "
                        f"{age * 1e3:.0f} ms (timeout {timeout * 1e3:.0f} ms)"
                    )

    def _install_signals(self) -> None:
        if threading.current_thread() is not threading.main_thread():
            return
        for sig in (signal.SIGINT, signal.SIGTERM):
            self._old_handlers[sig] = signal.signal(sig, self._on_signal)

    def _on_signal(self, signum: int, frame: Any) -> None:
        self._signal = signal.Signals(signum).name
        self._wake.set()  # the monitor sends the quick stop; this thread unwinds
        raise Terminated() if signum == signal.SIGTERM else KeyboardInterrupt

    def _trip(self, reason: str, kind: str = "fault") -> None:
        """Quick stop every drive now (idempotent); the next call raises."""
        with self._lock:
            if self._fault is not None or self.network is None:
                return
            detected = time.monotonic()
            self._fault = reason
            self.log.event(self._time, kind, reason)
            for k, node in enumerate(self.drives):
                rx = node.rpdo[1]
                rx[0].raw = CW_QUICK_STOP
                rx[1].raw = int(self._counts_cmd[k])
                rx.transmit()
            self.network.sync.transmit()  # a real drive applies synchronous RPDOs here
            self.quick_stop_latency = time.monotonic() - detected
            confirmed = self._confirm_stop(detected + self.cfg.drives.pdo_timeout)
            self.quick_stop_confirmed = time.monotonic() - detected
            self.log.event(
                self._time,
                "quick_stop",
                f"quick stop sent to {len(self.drives)} drives "
                f"{self.quick_stop_latency * 1e3:.2f} ms after the detection; "
                f"{confirmed} confirmed it (quick stop active or fault) within "
                f"{self.quick_stop_confirmed * 1e3:.2f} ms",
            )

    def _confirm_stop(self, deadline: float) -> int:
        """How many drives report Quick Stop Active or Fault by ``deadline`` (polls the
        TPDO statuswords the quick stop's SYNC brings back)."""

        def stopped(node: Any) -> bool:
            word = int(node.tpdo[1][0].raw)
            return word & SW_ENABLED_MASK == 0x0007 or bool(word & SW_FAULT_MASK)

        while True:
            count = sum(stopped(node) for node in self.drives)
            if count == len(self.drives) or time.monotonic() > deadline:
                return count
            time.sleep(2e-4)

    def _raise_if_stopped(self) -> None:
        if self._pending is not None and self._fault is None:
            self._trip(self._pending)
        if self._signal is not None:
            self._trip(f"interrupted ({self._signal})", kind="interrupt")
            raise Terminated() if self._signal == "SIGTERM" else KeyboardInterrupt
        if self._fault is not None:
            with self._lock:  # a quick stop in progress (monitor thread) completes first
                pass
            raise HardwareFault(
                f"hardware: {self._fault}; quick stop sent to every drive; log {self.log.path}"
            )

    # ---- Backend protocol -------------------------------------------------------------

    @property
    def n_motors(self) -> int:
        """Number of drives (active motors)."""
        return self.robot.n_motors

    @property
    def time(self) -> float:
        """Time since the last reset [s] (number of periods run × their lengths)."""
        return self._time

    def _set_period(self, period: float) -> None:
        if self._period is not None and np.isclose(period, self._period, rtol=0, atol=1e-12):
            return
        try:
            value, index = interpolation_period(period)
        except ValueError as exc:
            raise UserError(f"backend: {exc}") from None
        from canopen.sdo.exceptions import SdoError

        for k, node in enumerate(self.drives):
            try:
                node.sdo[0x60C2][1].raw = value
                node.sdo[0x60C2][2].raw = index
                node.sdo[0x1006].raw = int(round(period * 1e6))
            except SdoError as exc:
                self._trip(
                    f"{self._name(k)} did not take the control period {period:g} s (0x60C2): {exc}"
                )
                self._raise_if_stopped()
        self._period = period
        self._next_sync = None

    def _send_targets(self, counts: np.ndarray, pp: bool) -> None:
        for k, node in enumerate(self.drives):
            rx = node.rpdo[1]
            rx[1].raw = int(counts[k])
            if pp:  # a rising edge of "new set-point", applied immediately
                rx[0].raw = CW_ENABLE | CW_CHANGE_IMMEDIATELY
                rx.transmit()
                rx[0].raw = CW_ENABLE | CW_CHANGE_IMMEDIATELY | CW_NEW_SETPOINT
            else:
                rx[0].raw = CW_ENABLE
            rx.transmit()

    def _pace(self, period: float) -> None:
        """In real time, sleep until the next SYNC is due (schedule reset on an overrun)."""
        if not self.realtime:
            return
        now = time.monotonic()
        if self._next_sync is None or now > self._next_sync + period:
            if self._next_sync is not None:
                self.log.event(
                    self._time,
                    "overrun",
                    f"late by {(now - self._next_sync) * 1e3:.1f} ms; schedule reset",
                )
            self._next_sync = now
        else:
            time.sleep(max(0.0, self._next_sync - now))

    def _sync(self) -> float:
        """Arm the reply flags and send one SYNC; returns its monotonic time."""
        for node in self.drives:
            node.tpdo_fresh = [False, False]
        if isinstance(self.tracker, CanTracker):
            self.tracker.expect()
        sent = time.monotonic()
        self.network.sync.transmit()
        self._sync_times.append(sent)
        return sent

    def _cycle(self, theta: np.ndarray, period: float, phase: str) -> Observation:
        self._raise_if_stopped()
        self._set_period(period)
        counts = self.units.to_counts(theta)
        pp = self.cfg.drives.mode == "pp"
        with self._lock:  # a quick stop from the monitor must not be overwritten
            self._raise_if_stopped()
            self._send_targets(counts, pp)
        self._theta_cmd, self._counts_cmd = theta, counts
        self._pace(period)
        with self._lock:
            self._raise_if_stopped()
            sent = self._sync()
        if self._next_sync is not None:
            self._next_sync += period
        limit = self._await_replies(sent)
        frame = self.tracker.read(limit)
        cycle_time = time.monotonic() - sent
        self._note_late(cycle_time)
        frame, tracker_problem = self._usable_frame(frame, period)
        self._cycle_times.append(cycle_time)
        status = np.array([node.tpdo[1][0].raw for node in self.drives])
        positions = np.array([node.tpdo[1][1].raw for node in self.drives])
        velocities = np.array([node.tpdo[2][0].raw for node in self.drives])
        torques = np.array([node.tpdo[2][1].raw for node in self.drives])
        self._time += period
        obs = self._observation(positions, velocities, torques, frame)
        self.log.cycle(
            time=self._time,
            phase=phase,
            theta_cmd=theta,
            counts_cmd=counts,
            theta=obs.theta,
            theta_dot=obs.theta_dot,
            tau=obs.tau,
            statusword=status,
            tip=frame.position,
            tracker_status=frame.status,
            tracker_time=frame.time,
            quality=frame.quality,
            frame_number=frame.frame_number,
            cycle_time=cycle_time,
        )
        for k, word in enumerate(status):
            if word & SW_ENABLED_MASK != SW_ENABLED:
                state = "FAULT" if word & SW_FAULT_MASK else f"statusword 0x{int(word):04X}"
                self._trip(f"{self._name(k)} left Operation Enabled ({state})")
        if tracker_problem:
            self._trip(f"tracker frame {tracker_problem} at t = {self._time:.3f} s")
        self._raise_if_stopped()
        self._last = obs
        return obs

    def _wait_fresh(self, node: Any, deadline: float) -> bool:
        """Wait until both TPDOs of ``node`` arrived, ``deadline`` passed or the run was
        stopped; whether they arrived."""
        with node.tpdo[1].receive_condition:
            while not all(node.tpdo_fresh) and self._fault is None:
                remaining = deadline - time.monotonic()
                if remaining <= 0.0:
                    break
                node.tpdo[1].receive_condition.wait(remaining)
            return all(node.tpdo_fresh)

    def _await_replies(self, sent: float) -> float:
        """Every drive's TPDOs for the SYNC sent at ``sent`` (module docstring: due after
        ``pdo_timeout``, late up to ``pdo_miss_limit`` windows, then silent: trip);
        returns the monotonic time limit of this cycle's replies."""
        drives = self.cfg.drives
        due = sent + drives.pdo_timeout
        limit = sent + drives.pdo_timeout * drives.pdo_miss_limit
        self._late = []
        for k, node in enumerate(self.drives):
            if not self._wait_fresh(node, due):
                self._late.append(k)
                self._wait_fresh(node, limit)
            self._raise_if_stopped()
            if not all(node.tpdo_fresh):
                self._trip(
                    f"{self._name(k)} silent: no TPDO within "
                    f"{(limit - sent) * 1e3:.0f} ms of the SYNC "
                    f"(backend.drives.pdo_miss_limit {drives.pdo_miss_limit} × "
                    f"pdo_timeout {drives.pdo_timeout * 1e3:.0f} ms)"
                )
                self._raise_if_stopped()
        return limit

    def _note_late(self, cycle_time: float) -> None:
        """A ``late_pdo`` warning in the session log for a cycle whose replies came after
        ``pdo_timeout`` (``self._late``: the drives that missed it; none: the tracker)."""
        drives = self.cfg.drives
        if cycle_time <= drives.pdo_timeout:
            return
        self._late_cycles += 1
        who = ", ".join(self._name(k) for k in self._late) or "the tracker"
        self.log.event(
            self._time,
            "late_pdo",
            f"late replies ({who}): complete {cycle_time * 1e3:.0f} ms after the "
            f"SYNC (due within pdo_timeout {drives.pdo_timeout * 1e3:.0f} ms, "
            f"silent after {drives.pdo_miss_limit * drives.pdo_timeout * 1e3:.0f}"
            f" ms); the step waited for them: a slow host or bus, not a fault",
        )

    def _usable_frame(self, frame: TrackerFrame, period: float) -> tuple[TrackerFrame, str | None]:
        """The frame to log and observe, and why it stops the run (None: it does not).

        A ``no_new_frame`` within ``tracker.max_frame_age`` of the last good frame is that
        frame again, with status ``no_new_frame`` (a tracker slower than the control
        rate: the observation holds its newest measurement, as the EM tracker's user sees
        it); any other frame that is not ``ok`` stops the run."""
        if frame.ok:
            self._good_frame, self._frame_age = frame, 0.0
            return frame, None
        if frame.status != NO_NEW_FRAME:
            return frame, frame.status.replace("_", " ")
        self._frame_age += period
        limit = self.cfg.tracker.max_frame_age
        good = self._good_frame
        if good is None or self._frame_age > limit + 1e-9:
            return frame, (
                f"missing: no new frame for {self._frame_age:.3g} s "
                f"(backend.tracker.max_frame_age {limit:g} s)"
            )
        return TrackerFrame(
            NO_NEW_FRAME, good.position, good.time, good.quality, good.frame_number
        ), None

    def _observation(
        self,
        positions: np.ndarray,
        velocities: np.ndarray,
        torques: np.ndarray,
        frame: TrackerFrame,
    ) -> Observation:
        theta = self.units.from_counts(positions)
        tau = self.units.torque_from_units(torques)
        return Observation(
            time=self._time,
            theta=theta,
            theta_dot=self.units.from_counts(velocities),
            tau=tau,
            tau_true=tau.copy(),
            tip=frame.position.copy(),
            tip_true=frame.position.copy(),
        )

    def reset(self) -> Observation:
        """Move back to θ = 0 at ``home_speed`` × the velocity bounds (one period at a
        time, 0.1 s periods if none was used yet), wait two periods, set the time to 0."""
        self._check_open()
        period = self._period or 0.1
        step = self.cfg.home_speed * self.robot.velocity_bounds * period
        theta = self._theta_cmd.copy()
        while np.any(theta != 0.0):
            theta = theta - np.clip(theta, -step, step)
            self._cycle(theta, period, "reset")
        for _ in range(2):
            obs = self._cycle(np.zeros(self.n_motors), period, "reset")
        self._time = 0.0
        obs = Observation(
            time=0.0,
            theta=obs.theta,
            theta_dot=obs.theta_dot,
            tau=obs.tau,
            tau_true=obs.tau_true,
            tip=obs.tip,
            tip_true=obs.tip_true,
        )
        self._last = obs
        return obs

    def step(self, theta_cmd: np.ndarray, period: float) -> Observation:
        """One control period (see the module docstring). Raises ``CommandRejected``
        (nothing sent) for a command outside the bounds, ``HardwareFault`` after a fault
        and ``KeyboardInterrupt`` after Ctrl-C/SIGTERM (both after the quick stop)."""
        self._check_open()
        self._raise_if_stopped()
        try:
            theta = check_command(
                theta_cmd,
                self._theta_cmd,
                period,
                self.robot.position_bounds,
                self.robot.velocity_bounds,
                self._names,
            )
        except CommandRejected as exc:
            self.log.event(self._time, "command_rejected", str(exc))
            raise
        return self._cycle(theta, period, "run")

    def observe(self) -> Observation:
        """The observation the last ``reset``/``step`` returned."""
        self._check_open()
        if self._last is None:
            raise RuntimeError("observe() before reset()")
        return self._last

    def _check_open(self) -> None:
        if self._closed:
            raise RuntimeError("the hardware backend is closed")

    @property
    def session_log(self) -> Path:
        """This session's MCAP log (finished by ``close``)."""
        return self.log.path

    def timing(self) -> dict[str, float]:
        """Bring-up time and SYNC timing figures [s]: cycle (SYNC → last reply) mean and
        max, SYNC interval mean, std and max deviation from the period (real time); and
        the number of cycles with late replies (``late_cycles``)."""
        out: dict[str, float] = {
            "bring_up": getattr(self, "bring_up_time", float("nan")),
            "late_cycles": float(self._late_cycles),
        }
        if self._cycle_times:
            cycles = np.asarray(self._cycle_times)
            out.update(
                cycle_mean=float(cycles.mean()),
                cycle_max=float(cycles.max()),
                cycles=float(len(cycles)),
            )
        if len(self._sync_times) > 2 and self._period:
            gaps = np.diff(np.asarray(self._sync_times))
            out.update(
                sync_interval_mean=float(gaps.mean()),
                sync_interval_std=float(gaps.std()),
                sync_jitter_max=float(np.max(np.abs(gaps - self._period))),
            )
        return out

    def close(self) -> None:
        """Stop the drives (quick stop after a fault or signal, else disable operation),
        stop the monitor, restore the signal handlers, finish the log, leave the bus."""
        if self._closed:
            return
        self._closed = True
        if self._signal is not None:
            self._trip(f"interrupted ({self._signal})", kind="interrupt")
        self._monitor_stop.set()
        self._wake.set()
        if self._monitor is not None:
            self._monitor.join(timeout=1.0)
        for sig, handler in self._old_handlers.items():
            signal.signal(sig, handler)
        if self._fault is None and self.network is not None:
            for k, node in enumerate(self.drives):
                try:
                    node.sdo[0x6040].raw = CW_SWITCHED_ON
                except Exception as exc:  # best effort on the way out; logged
                    self.log.event(self._time, "close", f"{self._name(k)}: {exc}")
        if self.tracker is not None:
            self.tracker.close()
        timing = {k: f"{v:.6g}" for k, v in self.timing().items()}
        self.log.event(self._time, "close", f"session closed; timing {timing}")
        self.log.close(
            {
                "outcome": self._fault or "ok",
                **timing,
                "quick_stop_latency": f"{self.quick_stop_latency or float('nan'):.6g}",
            }
        )
        if self.network is not None:
            self.network.disconnect()
            self.network = None
        if self.emulator is not None:
            self.emulator.close()


def _mark(node: Any, k: int) -> None:
    """TPDO callback (bus thread): note that TPDO k+1 of ``node`` arrived."""
    cond = node.tpdo[1].receive_condition
    with cond:
        node.tpdo_fresh[k] = True
        cond.notify_all()
