"""``backend=hardware`` through the real drivers (canopen on python-can) against the
emulator on python-can's virtual bus, in-process: bring-up, units, both position modes,
refusal before the bus, every injected fault ending in a quick stop with a clear error and
a complete log, Ctrl-C, a standalone emulator, and the collect / track stages."""

from __future__ import annotations

import json
import os
import re
import signal
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from cli_helpers import assert_user_error, himpc, last_line
from mcap.reader import make_reader
from omegaconf import OmegaConf

from himpc_cli.backends.base import CommandRejected
from himpc_cli.backends.factory import make_backend
from himpc_cli.errors import Terminated, UserError
from himpc_cli.hardware.backend import HardwareBackend, HardwareFault
from himpc_cli.hardware.config import HardwareBackendConfig
from himpc_cli.hardware.emulator import ENABLED, FAULT, QUICK_STOP, EmulatedRobot
from himpc_cli.hydra_bridge import compose_config, split_hydra
from himpc_cli.robot.model import RobotModel
from himpc_cli.store import ArtifactStore

PERIOD = 0.02
_channels = iter(range(10**6))


def composed(*overrides: str) -> Any:
    """The collect stage config with ``backend=hardware`` and ``overrides``, as objects."""
    job, _ = split_hydra(compose_config("collect", ["backend=hardware", *overrides]))
    return OmegaConf.to_object(job)


@pytest.fixture
def emulated_hardware(tmp_path: Path) -> Iterator[Callable[..., HardwareBackend]]:
    """Factory of hardware backends, each with the emulator in-process on its own virtual
    channel; every backend made is closed at the end."""
    made: list[HardwareBackend] = []

    def make(*overrides: str) -> HardwareBackend:
        cfg = composed(
            "backend.emulate=true",
            f"backend.log_dir={tmp_path}",
            f"backend.bus.channel=test-{os.getpid()}-{next(_channels)}",
            *overrides,
        )
        backend = make_backend(cfg.backend, RobotModel(cfg.robot), cfg.noise, 0)
        made.append(backend)
        return backend

    yield make
    for backend in made:
        backend.close()


def read_log(path: Path) -> tuple[dict[str, list[dict[str, Any]]], dict[str, str]]:
    """Messages by topic and the ``himpc.hardware`` metadata of a session log (the reader
    checks the summary, so an unfinished file fails here)."""
    messages: dict[str, list[dict[str, Any]]] = {}
    with open(path, "rb") as f:
        reader = make_reader(f)
        for _, channel, message in reader.iter_messages():
            messages.setdefault(channel.topic, []).append(json.loads(message.data))
        metadata = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
    return messages, metadata["himpc.hardware"]


def ramp(backend: HardwareBackend, steps: int, speed: float = 0.5) -> np.ndarray:
    """Step towards +speed·t on every motor; returns the last command [rad]."""
    theta = np.zeros(backend.n_motors)
    for _ in range(steps):
        theta = theta + speed * PERIOD
        backend.step(theta, PERIOD)
    return theta


def test_bring_up_units_and_log(emulated_hardware):
    backend = emulated_hardware()
    emulator = backend.emulator
    assert emulator.drive_states() == [ENABLED] * 5
    assert [d.value(0x6061) for d in emulator.drives] == [8] * 5  # csp
    assert [d.value(0x1017) for d in emulator.drives] == [50] * 5  # heartbeat [ms]
    assert backend.bring_up_time < 5.0
    obs = backend.reset()
    assert obs.time == 0.0 and np.allclose(obs.theta, 0.0, atol=1e-3)
    theta = ramp(backend, 25)
    obs = backend.observe()
    assert backend.time == pytest.approx(25 * PERIOD)
    # the emulator's DART model got the command back from counts to within one count
    assert np.allclose(emulator.dart.command, theta, atol=2 * backend.units.rad_per_count)
    assert np.allclose(obs.theta, emulator.last.theta, atol=backend.units.rad_per_count)
    assert np.allclose(obs.tau, emulator.last.tau, atol=backend.units.newton_metre_per_unit)
    assert np.allclose(obs.tip, emulator.last.tip, atol=1e-7)
    assert np.all(np.abs(obs.theta - theta) < 0.05)
    backend.close()
    assert emulator.drive_states() == ["SWITCHED ON"] * 5
    messages, meta = read_log(backend.log.path)
    assert meta["outcome"] == "ok"
    cycles = messages["/hw/cycle"]
    assert [c["phase"] for c in cycles].count("run") == 25
    assert cycles[-1]["theta_cmd"] == pytest.approx(list(theta))
    assert {e["kind"] for e in messages["/hw/events"]} >= {"bring_up", "close"}


def test_profile_position_mode_and_unit_factors(emulated_hardware):
    backend = emulated_hardware(
        "backend.drives.mode=pp",
        "backend.drives.counts_per_revolution=[4096.0]",
        "backend.drives.gear_ratio=[10.0, 10.0, 20.0, 1.0, 1.0]",
    )
    emulator = backend.emulator
    assert [d.value(0x6061) for d in emulator.drives] == [1] * 5
    backend.reset()
    theta = ramp(backend, 20)
    assert np.allclose(emulator.dart.command, theta, atol=2 * backend.units.rad_per_count)
    assert backend.units.rad_per_count[2] == pytest.approx(2 * np.pi / (4096 * 20))


def test_out_of_bounds_refused_before_the_bus(emulated_hardware):
    backend = emulated_hardware()
    backend.reset()
    cycles = backend.emulator.cycles
    too_far = np.zeros(5)
    too_far[1] = 60.0  # elbow bound ±55 rad
    with pytest.raises(CommandRejected, match="position bounds"):
        backend.step(too_far, PERIOD)
    too_fast = np.zeros(5)
    too_fast[3] = 3.0  # 150 rad/s > 100
    with pytest.raises(CommandRejected, match="velocity bounds"):
        backend.step(too_fast, PERIOD)
    with pytest.raises(CommandRejected, match="not finite"):
        backend.step(np.full(5, np.nan), PERIOD)
    assert backend.emulator.cycles == cycles  # nothing reached the drives
    backend.step(np.full(5, 0.01), PERIOD)
    assert backend.emulator.cycles == cycles + 1


FAULTS = {
    "silent": (
        ["backend.faults.silent_motor=2", "backend.faults.silent_at=0.5"],
        "drive node 3 (motor 2, elbow2) silent",
    ),
    "emcy": (
        ["backend.faults.emcy_motor=1", "backend.faults.emcy_at=0.5"],
        "EMCY from drive node 2 (motor 1, elbow1): code 0x2310",
    ),
    "dropout": (["backend.faults.tracker_dropout_at=0.5"], "tracker frame missing"),
    "out_of_volume": (
        ["backend.faults.tracker_out_of_volume_at=0.5"],
        "tracker frame out of volume",
    ),
}


@pytest.mark.parametrize("fault", list(FAULTS))
def test_fault_quick_stops_every_drive_with_a_clear_error(emulated_hardware, fault):
    overrides, message = FAULTS[fault]
    backend = emulated_hardware(*overrides)
    backend.reset()
    emulator = backend.emulator
    done = 0
    with pytest.raises(HardwareFault) as info:
        for done in range(1, 40):
            backend.step(np.full(5, 0.01 * done), PERIOD)
    text = str(info.value)
    assert message in text and "quick stop" in text and "\n" not in text
    assert 14 <= done <= 17  # 0.5 s of robot time: 0.2 s of reset, then 20 ms periods
    states = emulator.drive_states()
    expected = {
        "silent": [QUICK_STOP, QUICK_STOP, ENABLED, QUICK_STOP, QUICK_STOP],
        "emcy": [QUICK_STOP, FAULT, QUICK_STOP, QUICK_STOP, QUICK_STOP],
    }
    assert states == expected.get(fault, [QUICK_STOP] * 5)
    assert backend.quick_stop_latency < PERIOD
    with pytest.raises(HardwareFault):  # stays stopped
        backend.step(np.full(5, 0.01 * done), PERIOD)
    held = emulator.dart.command.copy()
    backend.close()
    assert np.allclose(emulator.dart.command, held)
    messages, meta = read_log(backend.log.path)
    assert message in meta["outcome"]
    runs = [c for c in messages["/hw/cycle"] if c["phase"] == "run"]
    assert len(runs) >= done - 1
    assert all(c["tracker_status"] == "ok" for c in runs[:-1])
    kinds = [e["kind"] for e in messages["/hw/events"]]
    assert kinds.index("fault") < kinds.index("quick_stop") < kinds.index("close")


LATE = ["backend.faults.late_motor=2", "backend.faults.late_at=0.5", "backend.faults.late_by=0.2"]
"""Drive node 3 answers one SYNC 200 ms late (pdo_timeout 100 ms), its heartbeat going on."""


def test_one_late_reply_is_a_warning_and_the_step_waits_for_it(emulated_hardware):
    backend = emulated_hardware(*LATE)
    backend.reset()
    emulator = backend.emulator
    slowest = 0.0
    for k in range(1, 31):
        start = time.monotonic()
        obs = backend.step(np.full(5, 0.01 * k), PERIOD)
        slowest = max(slowest, time.monotonic() - start)
        # the reply to this step's own SYNC, never an older one
        assert np.allclose(obs.theta, emulator.last.theta, atol=backend.units.rad_per_count)
    assert slowest >= 0.2
    assert emulator.drive_states() == [ENABLED] * 5
    backend.close()
    messages, meta = read_log(backend.log.path)
    assert meta["outcome"] == "ok" and meta["late_cycles"] == "1"
    late = [e for e in messages["/hw/events"] if e["kind"] == "late_pdo"]
    assert len(late) == 1 and "drive node 3 (motor 2, elbow2)" in late[0]["message"]
    assert "not a fault" in late[0]["message"]
    assert not [e for e in messages["/hw/events"] if e["kind"] == "fault"]
    # one SYNC per cycle: the late step was not answered by a second SYNC
    assert len(messages["/hw/cycle"]) == emulator.cycles


def test_the_same_late_reply_trips_with_a_miss_limit_of_one(emulated_hardware):
    backend = emulated_hardware(*LATE, "backend.drives.pdo_miss_limit=1")
    backend.reset()
    with pytest.raises(
        HardwareFault,
        match=r"drive node 3 \(motor 2, elbow2\) silent: no "
        r"TPDO within 100 ms .*pdo_miss_limit 1",
    ):
        for k in range(1, 31):
            backend.step(np.full(5, 0.01 * k), PERIOD)


def test_a_drive_without_tpdos_trips_after_the_miss_limit(emulated_hardware):
    """The heartbeat timeout out of the way: the PDO rule alone stops a silent drive."""
    backend = emulated_hardware(
        "backend.faults.silent_motor=2",
        "backend.faults.silent_at=0.5",
        "backend.drives.heartbeat_timeout=30.0",
    )
    backend.reset()
    done = 0
    start = time.monotonic()
    with pytest.raises(HardwareFault) as info:
        for done in range(1, 40):
            start = time.monotonic()
            backend.step(np.full(5, 0.01 * done), PERIOD)
    waited = time.monotonic() - start
    assert "drive node 3 (motor 2, elbow2) silent: no TPDO within 300 ms" in str(info.value)
    assert "pdo_miss_limit 3 × pdo_timeout 100 ms" in str(info.value)
    assert 14 <= done <= 17 and 0.3 <= waited < 1.5
    assert backend.emulator.drive_states() == [
        QUICK_STOP,
        QUICK_STOP,
        ENABLED,
        QUICK_STOP,
        QUICK_STOP,
    ]


class _StallOnce(threading.Event):
    """The monitor's wake event; its next ``wait`` sleeps ``stall`` seconds (a host that
    does not schedule the monitor), once."""

    def __init__(self, stall: float) -> None:
        super().__init__()
        self.stall = stall

    def wait(self, timeout: float | None = None) -> bool:
        if self.stall:
            time.sleep(self.stall)
            self.stall = 0.0
        return super().wait(timeout)


def test_a_host_stall_is_not_taken_for_silent_drives(emulated_hardware):
    """Heartbeats unread and the monitor asleep for 0.4 s (> heartbeat_timeout 0.25 s): the
    drives' heartbeat ages restart after the stall, so nothing trips."""
    backend = emulated_hardware()
    backend.reset()
    receive = backend._on_heartbeat
    backend._on_heartbeat = lambda k: None  # the stalled host reads no heartbeat
    backend._wake = _StallOnce(0.4)
    time.sleep(0.5)
    backend._on_heartbeat = receive
    time.sleep(0.15)
    backend.step(np.full(5, 0.01), PERIOD)
    backend.close()
    messages, meta = read_log(backend.log.path)
    assert meta["outcome"] == "ok"
    assert "host_stall" in [e["kind"] for e in messages["/hw/events"]]


def test_pdo_miss_limit_is_checked():
    for bad in ("0", "-2"):
        cfg = composed("backend.emulate=true", f"backend.drives.pdo_miss_limit={bad}")
        with pytest.raises(
            UserError, match="backend.drives.pdo_miss_limit: must be a whole number >= 1"
        ):
            make_backend(cfg.backend, RobotModel(cfg.robot), cfg.noise, 0)


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_signal_quick_stops_and_interrupts(emulated_hardware, sig):
    previous = signal.getsignal(sig)
    backend = emulated_hardware()
    backend.reset()
    timer = threading.Timer(0.3, os.kill, (os.getpid(), sig))
    timer.start()
    try:
        with pytest.raises(KeyboardInterrupt) as raised:
            for k in range(1, 100000):
                backend.step(np.full(5, 1e-4 * (k % 1000)), PERIOD)
                time.sleep(0.002)
    finally:
        timer.cancel()
    backend.close()
    # SIGTERM unwinds as Terminated, so the CLI exits 143 and names SIGTERM
    assert isinstance(raised.value, Terminated) == (sig == signal.SIGTERM)
    assert backend.emulator.drive_states() == [QUICK_STOP] * 5
    assert signal.getsignal(sig) is previous
    messages, meta = read_log(backend.log.path)
    assert meta["outcome"] == f"interrupted ({sig.name})"
    assert [e["kind"] for e in messages["/hw/events"]].count("interrupt") == 1


class FakeAurora:
    """Stands in for ``sksurgerynditracker.nditracker.NDITracker``: a reference and a tip
    tool whose poses [mm], frame numbers and RMS quality [mm] the test sets."""

    frames: list[tuple[list[np.ndarray], list[int], list[float]]] = []

    def __init__(self, settings: dict[str, Any]) -> None:
        self.settings = settings

    def start_tracking(self) -> None:
        pass

    def get_frame(self) -> tuple[Any, ...]:
        poses, numbers, quality = self.frames.pop(0)
        return [0, 1], [0.5, 0.5], numbers, poses, quality

    def stop_tracking(self) -> None:
        pass

    def close(self) -> None:
        pass


def test_ndi_tracker_adapter(monkeypatch):
    import sys
    import types

    from himpc_cli.hardware.config import TrackerConfig
    from himpc_cli.hardware.tracker import NDITracker

    monkeypatch.setitem(sys.modules, "sksurgerynditracker", None)
    with pytest.raises(UserError, match="pip install scikit-surgerynditracker"):
        NDITracker(TrackerConfig(kind="ndi"))
    package = types.ModuleType("sksurgerynditracker")
    module = types.ModuleType("sksurgerynditracker.nditracker")
    module.NDITracker = FakeAurora
    monkeypatch.setitem(sys.modules, "sksurgerynditracker", package)
    monkeypatch.setitem(sys.modules, "sksurgerynditracker.nditracker", module)
    reference = np.eye(4)
    reference[:3, :3] = [[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]  # 90° about z
    reference[:3, 3] = [100.0, 0.0, 0.0]
    tip = np.eye(4)
    tip[:3, 3] = [100.0, 10.0, 50.0]  # 10 mm along the reference's x, 50 mm up
    lost = np.full((4, 4), np.nan)
    FakeAurora.frames = [
        ([reference, tip], [7, 7], [0.1, 0.2]),
        ([reference, tip], [7, 7], [0.1, 0.2]),
        ([reference, lost], [8, 8], [0.1, 0.0]),
        ([reference, tip], [9, 9], [0.1, 5.0]),
    ]
    base = [1.0, 0, 0, 0.001, 0, 1.0, 0, 0, 0, 0, 1.0, 0, 0, 0, 0, 1.0]
    tracker = NDITracker(TrackerConfig(kind="ndi", port="/dev/ttyUSB7", base_from_reference=base))
    assert tracker._device.settings == {"tracker type": "aurora", "serial port": "/dev/ttyUSB7"}
    first = tracker.read(0.0)
    assert first.ok and first.quality == pytest.approx(2e-4) and first.frame_number == 7
    assert first.position == pytest.approx([0.001 + 0.010, 0.0, 0.050])
    repeat = tracker.read(0.0)  # same frame number: not passed on again
    assert repeat.status == "no_new_frame" and np.all(np.isnan(repeat.position))
    lost_frame = tracker.read(0.0)
    assert lost_frame.status == "missing" and np.all(np.isnan(lost_frame.position))
    edge = tracker.read(0.0)
    assert edge.status == "out_of_volume" and np.all(np.isnan(edge.position))
    tracker.close()


def test_standalone_emulator_and_bring_up_errors(tmp_path):
    """The emulator started on its own (as ``himpc emulate`` does) and a host joining the
    same bus; a wrong rated torque, wrong node ids and an empty bus are one-line errors."""
    channel = f"test-standalone-{os.getpid()}"
    cfg = composed(f"backend.bus.channel={channel}", f"backend.log_dir={tmp_path}")
    robot = RobotModel(cfg.robot)
    emulator = EmulatedRobot(robot, cfg.backend, cfg.noise, 0).start()
    try:
        host = HardwareBackend(robot, cfg.backend, cfg.noise, 0)
        host.reset()
        host.step(np.full(5, 0.01), PERIOD)
        assert emulator.cycles >= 3 and emulator.drive_states() == [ENABLED] * 5
        host.close()
        wrong = composed(
            f"backend.bus.channel={channel}",
            f"backend.log_dir={tmp_path}",
            "backend.drives.rated_torque=[5.0]",
        )
        with pytest.raises(UserError, match="rated_torque: drive node 1 .* reports 10 N·m"):
            HardwareBackend(robot, wrong.backend, cfg.noise, 0)
        ids = composed(f"backend.bus.channel={channel}", "backend.drives.node_ids=[1, 2]")
        with pytest.raises(UserError, match="node_ids: needs 5 ids"):
            HardwareBackend(robot, ids.backend, cfg.noise, 0)
        milli = composed(f"backend.bus.channel={channel}", "backend.drives.rated_torque=[0.0043]")
        with pytest.raises(UserError, match="rated_torque: 0x6076 holds whole mN·m"):
            HardwareBackend(robot, milli.backend, cfg.noise, 0)
    finally:
        emulator.close()
    empty = composed(
        "backend.bus.channel=test-nobody",
        f"backend.log_dir={tmp_path}",
        "backend.drives.bringup_timeout=0.3",
        "backend.drives.sdo_timeout=0.1",
    )
    with pytest.raises(UserError, match="drive node 1 .* does not answer on virtual/test-nobody"):
        HardwareBackend(robot, empty.backend, cfg.noise, 0)


def test_config_defaults_and_yaml_agree():
    cfg = composed()
    assert isinstance(cfg.backend, HardwareBackendConfig)
    assert cfg.backend == HardwareBackendConfig()


def test_emulate_command_runs_and_refuses_the_dart_backend(tmp_path):
    result = himpc(
        "emulate",
        "duration=0.2",
        f"paths.root={tmp_path}",
        f"backend.bus.channel=test-cli-{os.getpid()}",
    )
    assert result.exit_code == 0, result.stdout + result.stderr
    assert "emulating 5 CiA 402 drives (node ids [1, 2, 3, 4, 5])" in result.stdout
    assert_user_error(
        himpc("emulate", "backend=dart", "duration=0.2", f"paths.root={tmp_path}"),
        "backend=hardware",
    )


@pytest.fixture(scope="module")
def hw_store(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, str]:
    """A store with a smoke dataset collected on the emulated hardware (robot with the
    default alternating link-length errors, as the other smoke stores)."""
    root = tmp_path_factory.mktemp("hardware") / "store"
    result = himpc(
        "collect",
        "backend=hardware",
        "backend.emulate=true",
        "collection=smoke",
        f"paths.root={root}",
        f"backend.bus.channel=test-collect-{os.getpid()}",
    )
    assert result.exit_code == 0, result.stdout + result.stderr
    return root, last_line(result)


@pytest.fixture(scope="module")
def hw_model(hw_store: tuple[Path, str]) -> Path:
    """``hw_store`` with a smoke model of its dataset; returns the store root."""
    root, dataset = hw_store
    result = himpc("train-bnn", "bnn=smoke", f"dataset={dataset}", f"paths.root={root}")
    assert result.exit_code == 0, result.stdout + result.stderr
    return root


def session_logs(root: Path, stage: str = "*") -> list[Path]:
    """Every hardware session log the stages kept in the store
    (``<root>/logs/<stage>-<UTC time>-<pid>/``), oldest first."""
    return sorted((root / "logs").glob(f"{stage}-*/hw-*.mcap"), key=lambda p: p.stat().st_mtime_ns)


@pytest.mark.slow  # a module fixture of a full stage run: in CI's slow list
def test_collect_on_hardware(hw_store):
    """A short collect through the CLI, drives and tracker emulated in-process."""
    root, dataset = hw_store
    frame, manifest = ArtifactStore(root).load_dataset(dataset)
    assert manifest["backend"] == "hardware" and len(frame) == 300
    assert np.all(np.isfinite(frame[[f"p_{a}" for a in "xyz"]].to_numpy()))
    logs = session_logs(root)
    assert len(logs) == 1
    messages, meta = read_log(logs[0])
    assert meta["outcome"] == "ok"
    assert sum(c["phase"] == "run" for c in messages["/hw/cycle"]) >= 300


def logged_path(message: str, root: Path, stage: str) -> Path:
    """The session log a fault or interrupt message names; it must lie in the store's
    ``logs/<stage>-*/`` folder."""
    match = re.search(r"(/\S+/hw-[^\s;]+\.mcap)", message)
    assert match, message
    path = Path(match.group(1))
    assert path.parent.parent == root / "logs" and path.parent.name.startswith(f"{stage}-")
    return path


def test_failed_collect_keeps_its_session_log_in_the_store(tmp_path):
    root = tmp_path / "store"
    result = himpc(
        "collect",
        "backend=hardware",
        "backend.emulate=true",
        "collection=smoke",
        "backend.faults.emcy_motor=1",
        "backend.faults.emcy_at=0.3",
        f"paths.root={root}",
        f"backend.bus.channel=test-cfail-{os.getpid()}",
    )
    line = assert_user_error(result, "EMCY from drive node 2", "quick stop sent to every drive")
    log = logged_path(line, root, "collect")
    messages, meta = read_log(log)
    assert meta["outcome"].startswith("EMCY from drive node 2")
    assert "quick_stop" in [e["kind"] for e in messages["/hw/events"]]
    assert session_logs(root, "collect") == [log]
    assert not (root / "datasets").exists() or not any((root / "datasets").iterdir())
    verified = himpc("store", "verify", "--root", root)  # the logs folder is no artifact
    assert verified.exit_code == 0 and "no problem found" in verified.stdout, verified.stdout


@pytest.mark.slow  # a module fixture of a full stage run: in CI's slow list
def test_bring_up_error_names_the_session_log(tmp_path):
    root = tmp_path / "store"
    result = himpc(
        "collect",
        "backend=hardware",
        "backend.emulate=true",
        "collection=smoke",
        f"paths.root={root}",
        f"backend.bus.channel=test-cbring-{os.getpid()}",
        "backend.tracker.node_id=5",
    )
    assert_user_error(result, "backend.tracker.node_id: 5 is a drive's id")  # before any log
    assert not (root / "logs").exists()
    refused = himpc(
        "collect",
        "backend=hardware",
        "collection=smoke",
        f"paths.root={root}",
        f"backend.bus.channel=test-nobody-{os.getpid()}",
        "backend.drives.bringup_timeout=0.3",
        "backend.drives.sdo_timeout=0.1",
    )
    line = assert_user_error(refused, "drive node 1", "does not answer")
    _, meta = read_log(logged_path(line, root, "collect"))
    assert meta["outcome"] == "ok"  # no fault: nothing was running


@pytest.mark.slow  # a module fixture of a full stage run: in CI's slow list
def test_interrupted_collect_names_its_session_log(tmp_path):
    root = tmp_path / "store"
    stop = threading.Event()

    def interrupt_once_running() -> None:  # SIGINT 0.5 s after the session log appears
        while not stop.wait(0.02):
            if session_logs(root, "collect"):
                time.sleep(0.5)
                os.kill(os.getpid(), signal.SIGINT)
                return

    watcher = threading.Thread(target=interrupt_once_running, daemon=True)
    watcher.start()
    try:
        result = himpc(
            "collect",
            "backend=hardware",
            "backend.emulate=true",
            "collection=smoke",
            "collection.n_samples=3000",
            f"paths.root={root}",
            f"backend.bus.channel=test-cint-{os.getpid()}",
        )
    finally:
        stop.set()
        watcher.join()
    assert result.exit_code == 130, result.stdout + result.stderr
    (log,) = session_logs(root, "collect")
    (line,) = [x for x in result.stderr.splitlines() if "interrupted (SIGINT)" in x]
    assert line.endswith(f"hardware session log: {log}")
    _, meta = read_log(log)
    assert meta["outcome"] == "interrupted (SIGINT)"


TRACK = [
    "controller=himpc",
    "path=circle",
    "path.duration=6",
    "backend=hardware",
    "backend.emulate=true",
]


@pytest.mark.slow
def test_himpc_track_on_hardware(hw_model):
    root = hw_model
    before = len(session_logs(root))
    result = himpc(
        "track", *TRACK, f"paths.root={root}", f"backend.bus.channel=test-track-{os.getpid()}"
    )
    assert result.exit_code == 0, result.stdout + result.stderr
    metrics = json.loads((root / "runs" / last_line(result) / "metrics.json").read_text())
    assert metrics["completed"] and metrics["controller"] == "himpc"
    assert metrics["rejected_commands"] == 0 and not metrics["any_violation"]
    logs = session_logs(root)
    assert len(logs) == before + 1
    messages, meta = read_log(logs[-1])
    assert meta["outcome"] == "ok" and float(meta["cycles"]) > 30


@pytest.mark.slow
def test_fault_during_track_is_stored_as_a_stopped_run(hw_model):
    """An EMCY mid-run: quick stop, then the run is stored as the DART loop stores an
    in-run fault (completed false, the fault record, the fault event on /events) with the
    session log inside the artifact, and compare flags it."""
    root = hw_model
    # from the straight posture (no positioning approach first): the EMCY lands in tracking
    result = himpc(
        "track",
        *TRACK,
        "path.start=home",
        "run.home_branch=none",
        f"paths.root={root}",
        "backend.faults.emcy_motor=3",
        "backend.faults.emcy_at=1.5",
        f"backend.bus.channel=test-fault-{os.getpid()}",
    )
    assert result.exit_code == 0, result.stdout + result.stderr
    assert "run incomplete: stopped by a fault" in result.stdout
    run_id = last_line(result)
    folder = root / "runs" / run_id
    metrics = json.loads((folder / "metrics.json").read_text())
    manifest = json.loads((folder / "manifest.json").read_text())
    assert not metrics["completed"] and not manifest["completed"]
    fault = metrics["fault"]
    assert fault == manifest["fault"] and fault["kind"] == "hardware_fault"
    assert "EMCY from drive node 4 (motor 3, pitch): code 0x2310" in fault["message"]
    assert "quick stop sent to every drive" in fault["message"]
    assert fault["time"] == pytest.approx(1.5, abs=0.25) and metrics["n_steps"] >= 5
    with open(folder / "log.mcap", "rb") as f:
        events = [
            json.loads(m.data) for _, c, m in make_reader(f).iter_messages() if c.topic == "/events"
        ]
    assert [e["kind"] for e in events if e["kind"] == "fault"] == ["fault"]
    messages, meta = read_log(folder / manifest["hardware_session"])
    assert meta["outcome"].startswith("EMCY from drive node 4")
    kept = logged_path(fault["message"], root, "track")  # the session's own log stays
    assert kept.read_bytes() == (folder / manifest["hardware_session"]).read_bytes()
    assert messages["/hw/cycle"][-1]["time"] == pytest.approx(1.5, abs=0.25)
    kinds = [e["kind"] for e in messages["/hw/events"]]
    assert kinds.index("fault") < kinds.index("quick_stop")
    compared = himpc("compare", f"runs=[{run_id}]", f"paths.root={root}")
    assert compared.exit_code == 0, compared.stdout + compared.stderr
    assert "stopped by a fault at step" in compared.stdout
    assert "hardware_fault" in compared.stdout


@pytest.mark.slow
def test_ctrl_c_during_track(hw_model, tmp_path):
    root = hw_model
    runs = set((root / "runs").glob("*"))
    log_dir = tmp_path / "session_logs"  # the Hydra run record is staged elsewhere until the end
    stop = threading.Event()

    def interrupt_once_running() -> None:  # SIGINT 1 s after the session log appears
        while not stop.wait(0.05):
            if list(log_dir.glob("hw-*.mcap")):
                time.sleep(1.0)
                os.kill(os.getpid(), signal.SIGINT)
                return

    watcher = threading.Thread(target=interrupt_once_running, daemon=True)
    watcher.start()
    try:
        result = himpc(
            "track",
            *TRACK,
            "path.duration=600",
            f"paths.root={root}",
            f"backend.log_dir={log_dir}",
            f"backend.bus.channel=test-int-{os.getpid()}",
        )
    finally:
        stop.set()
        watcher.join()
    assert result.exit_code == 130, result.stdout + result.stderr
    assert "interrupted" in result.stderr
    assert set((root / "runs").glob("*")) == runs
    logs = sorted(log_dir.glob("hw-*.mcap"))
    assert len(logs) == 1
    (line,) = [x for x in result.stderr.splitlines() if "interrupted (SIGINT)" in x]
    assert line.endswith(f"hardware session log: {logs[0]}")
    messages, meta = read_log(logs[-1])
    assert meta["outcome"] == "interrupted (SIGINT)"
    kinds = [e["kind"] for e in messages["/hw/events"]]
    assert "interrupt" in kinds and "quick_stop" in kinds
    assert sum(c["phase"] == "run" for c in messages["/hw/cycle"]) >= 3
