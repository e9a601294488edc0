"""Synthetic smooth regression data with known noise (benchmark and tests only)."""

from __future__ import annotations

import numpy as np


def smooth_regression(
    n: int,
    n_in: int,
    n_out: int,
    noise_std: float,
    rng: np.random.Generator,
    *,
    n_terms: int = 3,
    low: float = -1.0,
    high: float = 1.0,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Sums of random sines of the inputs plus a pairwise product, with Gaussian noise.

    Returns X (n, n_in) uniform in [low, high], clean F (n, n_out) of O(1) scale, and
    Y = F + noise_std * N(0, 1). Frequencies scale as 1/sqrt(n_in) so the difficulty does
    not explode with the input dimension.
    """
    x = rng.uniform(low, high, size=(n, n_in))
    xs = (x - 0.5 * (low + high)) / (0.5 * (high - low))
    f = np.zeros((n, n_out))
    for k in range(n_out):
        for _ in range(n_terms):
            a = rng.normal(size=n_in) * 1.5 / np.sqrt(n_in)
            f[:, k] += rng.uniform(0.3, 1.0) * np.sin(xs @ a + rng.uniform(0, 2 * np.pi))
        if n_in >= 2:
            i, j = rng.choice(n_in, size=2, replace=False)
            f[:, k] += 0.3 * xs[:, i] * xs[:, j]
    y = f + noise_std * rng.normal(size=f.shape)
    return x, f, y
