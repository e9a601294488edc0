"""Typed schema of ``backend=hardware``: CiA 402 drives over CANopen and an EM tracker.

``HardwareBackendConfig`` extends ``DartRealBackendConfig`` (a ``DartBackendConfig``) so
that it is accepted wherever a stage's ``backend`` field is (Hydra merges a subclass
schema into the field) and so that, with ``emulate: true`` or in ``himpc emulate``, the
inherited DART fields describe the emulated robot's physics and ``defects`` the real
robot's sources of error the emulator plays (the ``dart_real`` backend's defect model,
``backends/defects.py``; off by default here).
SI units throughout unless a field says otherwise (drive units are named per field).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from himpc_cli.backends.config import BACKEND_KINDS, DartRealBackendConfig
from himpc_cli.backends.defects import DefectsConfig
from himpc_cli.config.constraints import checked


@dataclass
class BusConfig:
    """The CAN bus as python-can opens it (``can.Bus(interface=..., channel=..., bitrate=...)``)."""

    interface: str = "virtual"
    """python-can interface: ``socketcan``, ``pcan``, ``kvaser``, ``ixxat``, ``virtual``, ..."""
    channel: str = "himpc"
    """Channel of that interface, e.g. ``can0`` (socketcan), ``PCAN_USBBUS1`` (pcan), ``0``
    (kvaser); for ``virtual`` any name shared by host and emulator in one process; for
    ``udp_multicast`` (between processes on one host, no kernel module) a multicast group
    address, e.g. ``239.74.163.2``."""
    bitrate: int = checked(1000000, ge=1)
    """Bit rate [bit/s] (ignored by interfaces that take it from the OS, e.g. socketcan)."""
    options: dict[str, Any] = field(default_factory=dict)
    """Further keyword arguments of the python-can interface, e.g. ``{port: 43113}`` for
    ``udp_multicast`` (the UDP port; give concurrent buses on one host their own) or
    ``{host: ..., port: ...}`` for ``socketcand``."""

    def kwargs(self) -> dict[str, Any]:
        """The keyword arguments of ``can.Bus`` / ``canopen.Network.connect``."""
        return {
            "interface": self.interface,
            "channel": self.channel,
            "bitrate": self.bitrate,
            **self.options,
        }


@dataclass
class DrivesConfig:
    """The CiA 402 drives, one per active motor of the robot, in motor order.

    Per-motor lists take one entry per active motor, or a single entry for all of them.
    Conversions: θ [rad] = 2π · counts / (counts_per_revolution · gear_ratio);
    θ̇ [rad/s] the same from the velocity actual value 0x606C [counts/s];
    τ [N·m] = gear_ratio · rated_torque · torque actual 0x6077 / 1000 (0x6077 is in
    thousandths of the motor's rated torque, ideal gearhead)."""

    node_ids: list[int] = checked(factory=list, ge=1, le=127)
    """CANopen node id (1-127) of each motor's drive; empty: 1, 2, ..., n."""
    mode: str = checked("csp", choices=("csp", "pp"))
    """Position mode: ``csp`` (cyclic synchronous position, 0x6060 = 8: the target is
    taken at every SYNC) or ``pp`` (profile position, 0x6060 = 1: a new set-point per
    period, applied immediately, at the profile velocity = the motor's velocity bound)."""
    counts_per_revolution: list[float] = checked(factory=lambda: [65536.0], min_length=1, gt=0.0)
    """Encoder counts per revolution of the motor shaft [counts/rev]."""
    gear_ratio: list[float] = checked(factory=lambda: [1.0], min_length=1, gt=0.0)
    """Motor-shaft revolutions per revolution of θ (the gearhead between the encoder and the
    capstan) [-]; 1 when θ is the encoder shaft's angle."""
    rated_torque: list[float] = checked(factory=list, gt=0.0)
    """Motor rated torque (object 0x6076, which the drive stores in whole mN·m) [N·m];
    empty: the robot's motor torque bounds rounded up to whole mN·m (the emulator's
    choice; set it for a real drive)."""
    heartbeat_period: float = checked(0.05, gt=0.0)
    """Producer heartbeat time written to each drive's 0x1017 at bring-up [s]."""
    heartbeat_timeout: float = checked(0.25, gt=0.0)
    """A drive whose last heartbeat is older than this is silent: quick stop [s]. The age
    counts only time the host itself ran: after a stall of the host (its safety monitor
    woke more than ``heartbeat_period`` late) every drive's age starts again from the
    end of the stall, as heartbeats queued during it are still to be read."""
    pdo_timeout: float = checked(0.1, gt=0.0)
    """Time within which every drive's TPDOs are due after a SYNC [s]. A reply later than
    this is late (a slow host or bus): the step waits on for it (its observation is
    always the reply to its own SYNC) and the session log records a ``late_pdo`` warning;
    it is no fault."""
    pdo_miss_limit: int = checked(3, ge=1)
    """In how many consecutive ``pdo_timeout`` windows after a SYNC a drive must answer
    it [-]: a reply in the first window is on time, in a later one late (a warning);
    none within ``pdo_miss_limit`` × ``pdo_timeout``: the drive is silent, quick stop.
    1: a reply after ``pdo_timeout`` already stops the run. A drive that stops
    altogether is usually caught sooner by its heartbeat (``heartbeat_timeout``)."""
    sdo_timeout: float = checked(0.3, gt=0.0)
    """SDO response timeout during bring-up [s]."""
    bringup_timeout: float = checked(2.0, gt=0.0)
    """Longest time for a drive to answer at all and to reach Operation Enabled [s]."""


@dataclass
class TrackerConfig:
    """The electromagnetic tracker: tip sensor position in the reference sensor's frame."""

    kind: str = checked("emulated", choices=("emulated", "ndi"))
    """``emulated`` (the emulator's tracker node on the CAN bus) or ``ndi`` (an NDI
    Aurora-type tracker through scikit-surgerynditracker)."""
    port: str = ""
    """Serial port of the NDI tracker, e.g. ``/dev/ttyUSB0`` or ``COM3``; empty: probe."""
    reference_port: int = checked(0, ge=0)
    """Index (0-based, in the order the NDI tracker reports its tools) of the reference
    sensor on the shaft."""
    tip_port: int = checked(1, ge=0)
    """Index of the tip sensor, same order."""
    base_from_reference: list[float] = checked(
        lengths=(16,),
        factory=lambda: [
            1.0,
            0.0,
            0.0,
            0.0,
            0.0,
            1.0,
            0.0,
            0.0,
            0.0,
            0.0,
            1.0,
            0.0,
            0.0,
            0.0,
            0.0,
            1.0,
        ],
    )
    """Homogeneous transform from the reference sensor's frame to the robot's base frame,
    4×4 row-major (translation in m); identity: the reference sensor frame is the base."""
    node_id: int = checked(100, ge=1, le=127)
    """CANopen node id of the emulated tracker (``kind: emulated``)."""
    volume_min: list[float] = checked(factory=lambda: [-0.25, -0.25, -0.25], lengths=(3,))
    """Emulated tracking volume, lower corner in the base frame [m]: a tip outside it is
    reported as out of volume."""
    volume_max: list[float] = checked(factory=lambda: [0.25, 0.25, 0.25], lengths=(3,))
    """Emulated tracking volume, upper corner [m]."""
    quality_limit: float = checked(1.0e-3, gt=0.0)
    """A frame whose reported RMS error exceeds this counts as out of volume [m]."""
    max_frame_age: float = checked(0.25, ge=0.0)
    """Longest time the backend passes on the last good frame when a period brings no new
    one (a tracker slower than the control rate, e.g. the paper's 5 Hz one with 0.1 s
    reset periods) [s]; the cycle is logged as ``no_new_frame``. Older: the run stops as
    on a missing frame. 0: every period needs a new frame."""


@dataclass
class FaultsConfig:
    """Faults the emulator injects (tests, drills); each at an emulated time since the
    emulator started [s], ``null`` = never. Drive faults name a motor index (0-based)."""

    silent_motor: int | None = checked(None, ge=0)
    """The drive of this motor falls silent: no heartbeat, PDO or SDO answer any more."""
    silent_at: float | None = checked(None, ge=0.0)
    """When the drive falls silent [s]."""
    emcy_motor: int | None = checked(None, ge=0)
    """The drive of this motor signals an EMCY and enters the FAULT state."""
    emcy_at: float | None = checked(None, ge=0.0)
    """When the EMCY is sent [s]."""
    emcy_code: int = checked(0x2310, ge=0, le=0xFFFF)
    """EMCY error code (CiA 301/402; 0x2310: continuous over-current)."""
    tracker_dropout_at: float | None = checked(None, ge=0.0)
    """From then on the emulated tracker reports its frames as missing [s]."""
    tracker_out_of_volume_at: float | None = checked(None, ge=0.0)
    """From then on the emulated tracker reports the tip as out of volume [s]."""
    late_motor: int | None = checked(None, ge=0)
    """The drive of this motor answers one SYNC late (its heartbeat goes on): a slow bus
    or host, not a dead drive."""
    late_at: float | None = checked(None, ge=0.0)
    """The first SYNC at or after this time is the one answered late [s]."""
    late_by: float = checked(0.0, ge=0.0)
    """How late that drive's TPDOs (and the tracker frame after them) come [s]."""


@dataclass
class HardwareBackendConfig(DartRealBackendConfig):
    """The real robot: CiA 402 drives over CANopen (canopen on python-can) and an EM tracker.

    With ``emulate: true`` the backend starts the emulator in-process on the same bus (the
    drives as CANopen nodes backed by the DART model configured by the inherited fields,
    with the inherited ``defects``, and the tracker node), which is how this machine runs
    ``backend=hardware``."""

    defects: DefectsConfig = field(default_factory=lambda: DefectsConfig(enabled=False))
    """The real robot's defects the EMULATOR plays (``emulate: true``, ``himpc emulate``;
    ignored on a real bus): the sizes of ``backend=dart_real``, off by default
    (``backend.defects.enabled=true`` switches them on; the emulated tracker then sends
    frames at ``defects.tracker_rate``)."""

    kind: str = checked("hardware", choices=BACKEND_KINDS)
    """Backend selector; ``hardware`` is this backend."""
    bus: BusConfig = field(default_factory=BusConfig)
    """The CAN bus."""
    drives: DrivesConfig = field(default_factory=DrivesConfig)
    """The drives, their node ids, timeouts and unit factors."""
    tracker: TrackerConfig = field(default_factory=TrackerConfig)
    """The EM tracker."""
    emulate: bool = False
    """Start the emulator in-process on ``bus`` (needed with the ``virtual`` interface,
    whose bus exists only inside one process)."""
    realtime: bool | None = None
    """Pace the SYNCs at the control period in wall-clock time; ``null``: real time unless
    ``emulate`` (the emulator runs one cycle per SYNC, as fast as the host sends them)."""
    home_speed: float = checked(0.2, gt=0.0, le=1.0)
    """Speed of the move back to θ = 0 in ``reset``, as a fraction of each velocity bound [-]."""
    faults: FaultsConfig = field(default_factory=FaultsConfig)
    """Faults the in-process emulator injects (``emulate: true`` only)."""
    log_dir: str | None = None
    """Where each hardware session writes its MCAP log ``hw-<UTC time>-<pid>-<n>.mcap``
    (commands, readings, events, the fault that stopped it); ``null``: a folder of its
    own in the store, ``<paths.root>/logs/<stage>-<UTC time>-<pid>/``, created when the
    session starts and kept whether the command succeeds or fails (every fault and
    interrupt message names the file); outside a stage the system temp directory's
    ``himpc_hardware_logs``."""
