"""The MCAP log of one hardware session, written as it runs.

Channels (JSON, one JSON schema each; ``log_time`` = wall clock in ns):

* ``/hw/cycle``: one message per SYNC cycle: backend ``time`` [s], ``phase`` (``reset``,
  ``run``), commanded ``theta_cmd`` [rad] and ``counts_cmd``, measured ``theta`` [rad],
  ``theta_dot`` [rad/s], ``tau`` [N·m], the drives' ``statusword``s, the tracker frame
  (``tip`` [m] or null, ``tracker_status``, ``tracker_time`` [s], ``quality`` [m],
  ``frame_number``) and ``cycle_time`` [s], the wall time from SYNC to the last reply;
* ``/hw/events``: ``kind`` (bring_up, command_rejected, fault, quick_stop, interrupt,
  overrun, close; the warnings late_pdo and host_stall, no faults: ``backend.py``) and
  ``message``.

The file is finished (summary and footer) by ``close``, which the backend calls on every
exit, a fault or Ctrl-C included, so the log is complete up to the stop. The metadata
record ``himpc.hardware`` holds the outcome (``ok`` or the fault) and the timing figures.
"""

from __future__ import annotations

import json
import math
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np
from mcap.writer import Writer

CYCLE, EVENTS = "/hw/cycle", "/hw/events"
NUM = {"type": ["number", "null"]}
ARRAY = {"type": "array", "items": NUM}
CYCLE_FIELDS = {
    "time": NUM,
    "phase": {"type": "string"},
    "theta_cmd": ARRAY,
    "counts_cmd": ARRAY,
    "theta": ARRAY,
    "theta_dot": ARRAY,
    "tau": ARRAY,
    "statusword": ARRAY,
    "tip": ARRAY,
    "tracker_status": {"type": "string"},
    "tracker_time": NUM,
    "quality": NUM,
    "frame_number": {"type": "integer"},
    "cycle_time": NUM,
}
EVENT_FIELDS = {"time": NUM, "kind": {"type": "string"}, "message": {"type": "string"}}
METADATA = "himpc.hardware"


def _clean(value: Any) -> Any:
    if isinstance(value, dict):
        return {k: _clean(v) for k, v in value.items()}
    if isinstance(value, np.ndarray):
        return [_clean(v) for v in value.tolist()]
    if isinstance(value, list | tuple):
        return [_clean(v) for v in value]
    if isinstance(value, float | np.floating):
        return float(value) if math.isfinite(value) else None
    if isinstance(value, np.integer):
        return int(value)
    return value


class SessionLog:
    """An MCAP file under ``directory`` named ``hw-<UTC time>-<pid>.mcap``."""

    def __init__(self, directory: Path, stem: str) -> None:
        directory.mkdir(parents=True, exist_ok=True)
        self.path = directory / f"{stem}.mcap"
        self._stream = open(self.path, "wb")  # noqa: SIM115 (closed by close())
        self._writer = Writer(self._stream)
        self._writer.start(profile="", library="himpc")
        self._ids: dict[str, int] = {}
        for channel, props in ((CYCLE, CYCLE_FIELDS), (EVENTS, EVENT_FIELDS)):
            name = channel.rsplit("/", 1)[-1].capitalize()
            schema = json.dumps(
                {"title": name, "type": "object", "properties": props}, sort_keys=True
            ).encode()
            sid = self._writer.register_schema(f"himpc.hw.{name}", "jsonschema", schema)
            self._ids[channel] = self._writer.register_channel(channel, "json", sid)
        self._sequence = 0
        self._lock = threading.Lock()  # the safety monitor writes events from its thread
        self.events: list[dict[str, Any]] = []
        self.closed = False

    def _write(self, channel: str, message: dict[str, Any]) -> None:
        data = json.dumps(_clean(message)).encode()
        with self._lock:
            if self.closed:
                return
            now = time.time_ns()
            self._sequence += 1
            self._writer.add_message(
                self._ids[channel],
                log_time=now,
                publish_time=now,
                data=data,
                sequence=self._sequence,
            )

    def cycle(self, **fields: Any) -> None:
        """One SYNC cycle (fields of ``CYCLE_FIELDS``)."""
        self._write(CYCLE, fields)

    def event(self, time_s: float, kind: str, message: str) -> None:
        """An event at backend time ``time_s`` [s]."""
        entry = {"time": time_s, "kind": kind, "message": message}
        self.events.append(entry)
        self._write(EVENTS, entry)

    def close(self, metadata: dict[str, str]) -> None:
        """Write the metadata, summary and footer; idempotent."""
        with self._lock:
            if self.closed:
                return
            self._writer.add_metadata(METADATA, metadata)
            self._writer.finish()
            self._stream.close()
            self.closed = True
