"""Read the time series the figures need from a run's ``log.mcap`` (the channel layout of
``himpc_cli/tracking/runlog.py``); tracking steps only (the approach is left out)."""

from __future__ import annotations

import io
import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from mcap.exceptions import McapError
from mcap.reader import make_reader

from himpc_cli.errors import UserError

AXES = ("x", "y", "z")
TOPICS = ("/reference", "/tip", "/prediction", "/motors")


@dataclass
class TrackSeries:
    """Per tracking step: control time [s] and positions [m] (rows: steps, columns x y z)."""

    t: np.ndarray
    reference: np.ndarray
    tip: np.ndarray
    """Noiseless (true) tip."""
    error: np.ndarray
    """true tip − reference."""
    pred_tip: np.ndarray
    """BNN-predicted tip P̃(θ) at the measured θ."""
    pred_sigma: np.ndarray
    """BNN σ_P(θ) at the measured θ."""
    theta: np.ndarray
    """Measured motor positions [rad] (rows: steps, columns: active motors)."""


def _point(value: dict | None) -> list[float]:
    value = value or {}
    return [np.nan if value.get(a) is None else float(value[a]) for a in AXES]


def read_track_series(path: Path | bytes) -> TrackSeries:
    """The tracking-phase series of one run log, a file or its bytes (as
    ``ArtifactStore.read_file`` gives them); UserError if unreadable."""
    steps: dict[int, dict[str, dict]] = {}
    try:
        with (io.BytesIO(path) if isinstance(path, bytes) else open(path, "rb")) as f:
            for _schema, channel, message in make_reader(f).iter_messages(topics=list(TOPICS)):
                msg = json.loads(message.data)
                if msg.get("phase") != "track":
                    continue
                steps.setdefault(int(msg["step"]), {})[channel.topic] = msg
    except (OSError, McapError, ValueError, KeyError) as exc:
        where = "run log" if isinstance(path, bytes) else path
        raise UserError(f"{where}: unreadable run log: {str(exc).splitlines()[0]}") from None
    rows = [steps[k] for k in sorted(steps) if all(t in steps[k] for t in TOPICS)]

    def col(topic: str, key: str) -> np.ndarray:
        return np.array([_point(r[topic].get(key)) for r in rows], float).reshape(-1, 3)

    t = np.array([float(r["/tip"]["t"]) for r in rows], float)
    return TrackSeries(t=t, reference=col("/reference", "reference"), tip=col("/tip", "true"),
                       error=col("/tip", "error"), pred_tip=col("/prediction", "tip"),
                       pred_sigma=col("/prediction", "sigma"), theta=_motors(rows))


def _motors(rows: list[dict[str, dict]]) -> np.ndarray:
    values = [[np.nan if v is None else float(v) for v in r["/motors"]["theta"]] for r in rows]
    width = len(values[0]) if values else 0
    return np.array(values, float).reshape(-1, width)
