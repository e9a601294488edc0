"""Read the time series the figures need from a run's ``log.mcap`` (the channel layout of
``himpc_cli/tracking/runlog.py``): the tracking steps, and apart from them the tip during
the approach (``phase`` ``approach``), which no metric counts."""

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
    approach_t: np.ndarray
    """Control time [s] of the approach steps (≤ 0: it ends as the tracking starts)."""
    approach_tip: np.ndarray
    """Noiseless tip [m] over the approach steps."""
    approach_error: np.ndarray
    """true tip − reference over the approach steps (the reference: the path's first
    point)."""

    def lead_in(self, first: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(t, tip, error) of the positioning before tracking step ``first`` (the start
        of the error window): the approach steps, then the tracking steps up to and
        including ``first`` (so the trace joins the tracking's)."""
        end = min(first + 1, len(self.t)) if first > 0 or len(self.approach_t) else 0
        return (
            np.concatenate([self.approach_t, self.t[:end]]),
            np.concatenate([self.approach_tip, self.tip[:end]]),
            np.concatenate([self.approach_error, self.error[:end]]),
        )

    def tracking(self, first: int) -> TrackSeries:
        """The series from tracking step ``first`` on (no approach)."""
        first = min(max(first, 0), len(self.t))
        empty = np.zeros((0, 3))
        return TrackSeries(
            t=self.t[first:],
            reference=self.reference[first:],
            tip=self.tip[first:],
            error=self.error[first:],
            pred_tip=self.pred_tip[first:],
            pred_sigma=self.pred_sigma[first:],
            theta=self.theta[first:],
            approach_t=np.zeros(0),
            approach_tip=empty,
            approach_error=empty,
        )


def _point(value: dict | None) -> list[float]:
    value = value or {}
    return [np.nan if value.get(a) is None else float(value[a]) for a in AXES]


def read_track_series(path: Path | bytes) -> TrackSeries:
    """The tracking-phase series of one run log, a file or its bytes (as
    ``ArtifactStore.read_file`` gives them); UserError if unreadable."""
    steps: dict[int, dict[str, dict]] = {}
    approach: dict[int, dict] = {}
    try:
        with io.BytesIO(path) if isinstance(path, bytes) else open(path, "rb") as f:
            for _schema, channel, message in make_reader(f).iter_messages(topics=list(TOPICS)):
                msg = json.loads(message.data)
                if msg.get("phase") == "approach" and channel.topic == "/tip":
                    approach[int(msg["step"])] = msg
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
    lead = [approach[k] for k in sorted(approach)]
    return TrackSeries(
        t=t,
        reference=col("/reference", "reference"),
        tip=col("/tip", "true"),
        error=col("/tip", "error"),
        pred_tip=col("/prediction", "tip"),
        pred_sigma=col("/prediction", "sigma"),
        theta=_motors(rows),
        approach_t=np.array([float(m["t"]) for m in lead], float),
        approach_tip=np.array([_point(m.get("true")) for m in lead], float).reshape(-1, 3),
        approach_error=np.array([_point(m.get("error")) for m in lead], float).reshape(-1, 3),
    )


def _motors(rows: list[dict[str, dict]]) -> np.ndarray:
    values = [[np.nan if v is None else float(v) for v in r["/motors"]["theta"]] for r in rows]
    width = len(values[0]) if values else 0
    return np.array(values, float).reshape(-1, width)
