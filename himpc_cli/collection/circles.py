"""Reference tip trajectories of the training-data collection (paper IV-A-1).

The tip follows circles of the configured radii in x-y, one after the other, each in one
lap at constant angular speed while z oscillates sinusoidally about the centre. Successive
circles turn in opposite directions (0 → 2π, then 2π → 0, ...), so the roll, which turns
the bending plane, stays within one turn of home. Between circles a quintic blend moves
the tip radially at φ = 0 (not recorded).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from himpc_cli.config.collection import CollectionConfig


@dataclass(frozen=True)
class Segment:
    """A piece of the collection path sampled at the command period."""

    name: str
    """Human-readable name used in progress and error messages."""
    targets: np.ndarray
    """Tip targets [m], shape (N, 3)."""
    recorded: bool
    """Whether the samples of this segment go into the dataset."""
    trajectory: int
    """Index of the circle the segment belongs to (-1 for transitions)."""


def quintic(s: np.ndarray) -> np.ndarray:
    """Quintic time law with zero velocity and acceleration at both ends, s ∈ [0, 1]."""
    return s**3 * (10.0 - 15.0 * s + 6.0 * s**2)


def samples_per_circle(cfg: CollectionConfig) -> list[int]:
    """Split ``n_samples`` over the circles as evenly as possible."""
    n = len(cfg.radii)
    base, extra = divmod(cfg.n_samples, n)
    return [base + (1 if k < extra else 0) for k in range(n)]


def circle(cfg: CollectionConfig, k: int, n_samples: int) -> np.ndarray:
    """Targets of circle k [m], shape (n_samples, 3), one per command period."""
    fraction = np.arange(1, n_samples + 1) / n_samples
    phi = 2.0 * np.pi * (fraction if k % 2 == 0 else 1.0 - fraction)
    cx, cy, cz = cfg.center
    radius = cfg.radii[k]
    z = cz + cfg.z_amplitude * np.sin(2.0 * np.pi * cfg.z_periods_per_circle * fraction)
    return np.column_stack([cx + radius * np.cos(phi), cy + radius * np.sin(phi), z])


def collection_segments(cfg: CollectionConfig) -> list[Segment]:
    """The whole collection path: circle 0, blend, circle 1, blend, ..."""
    n_blend = max(1, int(round(cfg.approach_duration / cfg.sample_period)))
    segments: list[Segment] = []
    counts = samples_per_circle(cfg)
    for k, count in enumerate(counts):
        if k > 0:
            start = segments[-1].targets[-1]
            end = circle(cfg, k, count)[0]
            s = quintic(np.arange(1, n_blend + 1) / n_blend)[:, None]
            segments.append(Segment(f"blend {k - 1}->{k}", start + s * (end - start), False, -1))
        radius_mm = cfg.radii[k] * 1e3
        segments.append(
            Segment(f"circle {k} (r = {radius_mm:g} mm)", circle(cfg, k, count), True, k)
        )
    return segments
