"""Point-wise train/test split of a dataset (paper IV-A-1: 70/30)."""

from __future__ import annotations

import numpy as np

from himpc_cli.errors import UserError


def assign_split(n: int, test_fraction: float, seed: int, field: str = "collection") -> np.ndarray:
    """Random ``"train"``/``"test"`` labels, shape (n,), reproducible from the seed."""
    rng = np.random.default_rng([seed, 0x5EED])
    n_test = int(round(test_fraction * n))
    if n_test < 1 or n - n_test < 2:
        raise UserError(f"{field}: {n} samples are too few for a test_fraction of "
                        f"{test_fraction}")
    labels = np.full(n, "train", dtype=object)
    labels[rng.permutation(n)[:n_test]] = "test"
    return labels
