"""Point-wise train/test split of a dataset (paper IV-A-1: 70/30)."""

from __future__ import annotations

import numpy as np

from himpc_cli.errors import UserError

MIN_TEST_ROWS = 1
"""Smallest test split [rows]."""
MIN_TRAIN_ROWS = 2
"""Smallest train split [rows] (the BNN's standardisation needs two)."""


def check_split_sizes(n_test: int, n_train: int, what: str) -> None:
    """UserError stating the rule (≥ 1 test and ≥ 2 train rows) if a split breaks it."""
    if n_test < MIN_TEST_ROWS or n_train < MIN_TRAIN_ROWS:
        raise UserError(
            f"{what} gives {n_test} test and {n_train} train rows; a split needs "
            f"≥ {MIN_TEST_ROWS} test and ≥ {MIN_TRAIN_ROWS} train rows"
        )


def assign_split(n: int, test_fraction: float, seed: int, field: str = "collection") -> np.ndarray:
    """Random ``"train"``/``"test"`` labels, shape (n,), reproducible from the seed."""
    rng = np.random.default_rng([seed, 0x5EED])
    n_test = int(round(test_fraction * n))
    check_split_sizes(n_test, n - n_test, f"{field}: test_fraction {test_fraction} of {n} rows")
    labels = np.full(n, "train", dtype=object)
    labels[rng.permutation(n)[:n_test]] = "test"
    return labels
