"""The EM-tracker adapter: the tip sensor's position in the reference sensor's frame,
mapped to the robot's base frame, with its time stamp and quality.

A frame is ``ok``, ``missing`` (no measurement: sensor not seen, tracker silent),
``no_new_frame`` (the same frame number as last time: a tracker slower than the polling)
or ``out_of_volume``; a frame that is not ``ok`` carries NaN coordinates, never the last
good value (the backend decides whether to pass the last good frame on,
``TrackerConfig.max_frame_age``). Two implementations:

* ``CanTracker``: the emulator's tracker node, read from its TPDOs after each SYNC;
* ``NDITracker``: an NDI Aurora-type tracker through scikit-surgerynditracker (imported
  only when used; a clear error if it is not installed).
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from himpc_cli.errors import UserError
from himpc_cli.hardware import od as odefs
from himpc_cli.hardware.config import TrackerConfig

OK, MISSING, OUT_OF_VOLUME, NO_NEW_FRAME = "ok", "missing", "out_of_volume", "no_new_frame"
STATUS_NAMES = {
    odefs.TRACKER_OK: OK,
    odefs.TRACKER_MISSING: MISSING,
    odefs.TRACKER_OUT_OF_VOLUME: OUT_OF_VOLUME,
}


@dataclass(frozen=True)
class TrackerFrame:
    """One tracker reading."""

    status: str
    """``ok``, ``missing``, ``no_new_frame`` or ``out_of_volume``."""
    position: np.ndarray
    """Tip position in the robot's base frame [m], shape (3,); NaN unless ``ok``."""
    time: float
    """The tracker's time stamp of the frame [s] (its own clock); NaN if missing."""
    quality: float
    """RMS error the tracker reports for the frame [m]; NaN if unknown."""
    frame_number: int
    """The tracker's frame counter (-1 if missing)."""

    @property
    def ok(self) -> bool:
        """Whether the frame holds a valid measurement."""
        return self.status == OK


def missing_frame() -> TrackerFrame:
    """A frame reporting that no new measurement arrived."""
    return TrackerFrame(MISSING, np.full(3, np.nan), float("nan"), float("nan"), -1)


def no_new_frame(number: int) -> TrackerFrame:
    """A frame reporting that the tracker's newest frame (``number``) was already read."""
    return TrackerFrame(NO_NEW_FRAME, np.full(3, np.nan), float("nan"), float("nan"), number)


def base_transform(cfg: TrackerConfig) -> np.ndarray:
    """``tracker.base_from_reference`` as a 4×4 matrix; raises ``UserError`` if malformed."""
    values = np.asarray(cfg.base_from_reference, dtype=float)
    if values.shape != (16,) or not np.all(np.isfinite(values)):
        raise UserError(
            "backend.tracker.base_from_reference: needs 16 finite numbers "
            "(a 4x4 row-major homogeneous transform)"
        )
    matrix = values.reshape(4, 4)
    if not np.allclose(matrix[3], [0.0, 0.0, 0.0, 1.0]):
        raise UserError("backend.tracker.base_from_reference: last row must be 0 0 0 1")
    return matrix


class Tracker(Protocol):
    """What the hardware backend needs from a tracker."""

    def read(self, deadline: float) -> TrackerFrame:
        """The newest frame taken since the last ``read`` (``time.monotonic()`` deadline
        for it to arrive); ``no_new_frame`` if the tracker has none newer than the last
        one read, ``missing`` if nothing arrived."""
        ...

    def close(self) -> None:
        """Release the tracker."""
        ...


class CanTracker:
    """The emulated tracker node's TPDOs (see ``od.tracker_dictionary``), on the host."""

    def __init__(self, network: Any, cfg: TrackerConfig) -> None:
        import canopen

        self._base = base_transform(cfg)
        self.node = canopen.RemoteNode(cfg.node_id, odefs.tracker_dictionary(cfg.node_id))
        network.add_node(self.node)
        self.node.tpdo.read(from_od=True)  # its fixed mapping, known from the dictionary
        self._maps = [self.node.tpdo[i] for i in (1, 2, 3)]
        self._cond = threading.Condition()
        self._fresh = [False, False, False]
        for k, pdo in enumerate(self._maps):
            pdo.add_callback(lambda _m, k=k: self._received(k))
        self._last_number: int | None = None

    def _received(self, k: int) -> None:
        with self._cond:
            self._fresh[k] = True
            self._cond.notify_all()

    def expect(self) -> None:
        """Forget the frame parts received so far (call right before a SYNC)."""
        with self._cond:
            self._fresh = [False, False, False]

    def read(self, deadline: float) -> TrackerFrame:
        with self._cond:
            while not all(self._fresh):
                remaining = deadline - time.monotonic()
                if remaining <= 0.0:
                    return missing_frame()
                self._cond.wait(remaining)
            first, second, third = self._maps
            raw = np.array([first[0].raw, first[1].raw, second[0].raw], dtype=float)
            status = STATUS_NAMES.get(int(second[1].raw), MISSING)
            number = int(second[2].raw)
            stamp = third[0].raw * 1.0e-6
            quality = third[1].raw * odefs.TRACKER_QUALITY_UNIT
        if number == self._last_number:
            return no_new_frame(number)
        self._last_number = number
        if status != OK:
            return TrackerFrame(status, np.full(3, np.nan), stamp, quality, number)
        reference = raw * odefs.TRACKER_POSITION_UNIT
        position = self._base[:3, :3] @ reference + self._base[:3, 3]
        return TrackerFrame(OK, position, stamp, quality, number)

    def close(self) -> None:
        """Nothing to release: the node lives on the backend's network."""


class NDITracker:
    """An NDI Aurora-type EM tracker (scikit-surgerynditracker), tip in the reference frame.

    ``get_frame`` returns per tool a 4×4 pose in mm (NaN when the tool is not seen) and an
    RMS quality in mm; the tip position is T_ref⁻¹ · T_tip's translation, mapped to the
    base frame by ``base_from_reference``. A pose of NaN is ``missing``; a quality beyond
    ``quality_limit`` is treated as ``out_of_volume`` (the field's edge degrades the fit
    before the tool is lost)."""

    def __init__(self, cfg: TrackerConfig) -> None:
        try:
            from sksurgerynditracker.nditracker import NDITracker as _Device
        except ImportError:
            raise UserError(
                "backend.tracker.kind=ndi needs scikit-surgerynditracker: "
                "pip install scikit-surgerynditracker"
            ) from None
        self._cfg = cfg
        self._base = base_transform(cfg)
        settings: dict[str, Any] = {"tracker type": "aurora"}
        if cfg.port:
            settings["serial port"] = cfg.port
        try:
            self._device = _Device(settings)
            self._device.start_tracking()
        except Exception as exc:  # the library raises plain IOError/ValueError/... here
            raise UserError(
                f"backend.tracker: cannot open the NDI tracker "
                f"({cfg.port or 'probed ports'}): {exc}"
            ) from None
        self._last_number: int | None = None

    def read(self, deadline: float) -> TrackerFrame:
        _handles, stamps, numbers, poses, quality = self._device.get_frame()
        ref, tip = self._cfg.reference_port, self._cfg.tip_port
        if max(ref, tip) >= len(poses):
            raise UserError(
                f"backend.tracker: the tracker reports {len(poses)} tools, "
                f"reference_port={ref} / tip_port={tip} do not exist"
            )
        number = int(numbers[tip])
        if number == self._last_number:
            return no_new_frame(number)
        self._last_number = number
        t_ref, t_tip = np.asarray(poses[ref], float), np.asarray(poses[tip], float)
        stamp = float(stamps[tip])
        rms = float(max(quality[ref], quality[tip])) * 1e-3
        if not (np.all(np.isfinite(t_ref)) and np.all(np.isfinite(t_tip))):
            return TrackerFrame(MISSING, np.full(3, np.nan), stamp, rms, number)
        if rms > self._cfg.quality_limit:
            return TrackerFrame(OUT_OF_VOLUME, np.full(3, np.nan), stamp, rms, number)
        tip_in_ref = np.linalg.solve(t_ref, t_tip)[:3, 3] * 1e-3
        return TrackerFrame(
            OK, self._base[:3, :3] @ tip_in_ref + self._base[:3, 3], stamp, rms, number
        )

    def close(self) -> None:
        self._device.stop_tracking()
        self._device.close()
