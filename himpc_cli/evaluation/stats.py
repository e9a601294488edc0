"""Rank correlation, medians and the distance of postures from the data, for the
out-of-distribution tests (coverage and NLL are in :mod:`.metrics`)."""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree
from scipy.stats import spearmanr


def spearman(a: np.ndarray, b: np.ndarray) -> float | None:
    """Spearman rank correlation of two 1-D samples; None if either is constant or there
    are fewer than 3 points (undefined)."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    if a.size < 3 or np.ptp(a) == 0.0 or np.ptp(b) == 0.0:
        return None
    return float(spearmanr(a, b).statistic)


def median_or_none(values: list[float | None]) -> float | None:
    """Median of the defined values (None if there are none)."""
    kept = [v for v in values if v is not None and np.isfinite(v)]
    return float(np.median(kept)) if kept else None


class PostureDistance:
    """Nearest-neighbour distance to a set of data postures, in data-std units.

    ``postures`` (M, n) [rad]; the distance of θ is min_m ‖(θ − θ_m) / s‖ with s the
    per-motor std of the postures (a constant motor counts with std 1)."""

    def __init__(self, postures: np.ndarray) -> None:
        postures = np.asarray(postures, float)
        std = postures.std(axis=0)
        self.std = np.where(std > 0, std, 1.0)
        self.tree = cKDTree(postures / self.std)

    def __call__(self, thetas: np.ndarray) -> np.ndarray:
        """Distances (N,) of θ (N, n) [data stds]."""
        dist, _ = self.tree.query(np.atleast_2d(thetas) / self.std, k=1)
        return np.asarray(dist, float)
