"""Train/test split of an imported file (``import-data split=...``)."""

from __future__ import annotations

from typing import Any

import numpy as np
import pandas as pd

from himpc_cli.collection.split import assign_split, check_split_sizes
from himpc_cli.errors import UserError


def pattern_codes(values: pd.Series) -> tuple[np.ndarray, dict[int, str]]:
    """Integer code per row (in order of first appearance) and code → pattern name."""
    names = [str(v) for v in values.tolist()]
    order = list(dict.fromkeys(names))
    index = {name: k for k, name in enumerate(order)}
    return np.asarray([index[n] for n in names], dtype=np.int64), dict(enumerate(order))


def _by_trajectory(patterns: pd.Series, cfg: Any) -> np.ndarray:
    names = patterns.astype(str).to_numpy()
    present = list(dict.fromkeys(names.tolist()))
    wanted = [str(p) for p in cfg.test_patterns]
    if wanted:
        unknown = [p for p in wanted if p not in present]
        if unknown:
            raise UserError(
                f"test_patterns: no pattern(s) {', '.join(unknown)} in column "
                f"'{cfg.columns.pattern}' (it has: {', '.join(present)})"
            )
        test = set(wanted)
    else:
        if not 0.0 < float(cfg.test_fraction) < 1.0:
            raise UserError(f"test_fraction: must be in (0, 1), got {cfg.test_fraction!r}")
        rng = np.random.default_rng([int(cfg.seed), 0x5EED])
        test, n_test = set(), 0
        for k in rng.permutation(len(present)):
            if n_test >= cfg.test_fraction * len(names):
                break
            test.add(present[k])
            n_test += int((names == present[k]).sum())
    labels = np.where(np.isin(names, list(test)), "test", "train").astype(object)
    check_split_sizes(
        int((labels == "test").sum()),
        int((labels == "train").sum()),
        f"split=by_trajectory with test patterns {sorted(test)} of {', '.join(present)}",
    )
    return labels


def _by_column(values: pd.Series, column: str) -> np.ndarray:
    labels = values.astype(str).str.strip().str.lower().to_numpy()
    bad = sorted(set(labels.tolist()) - {"train", "test"})
    if bad:
        raise UserError(
            f"columns.split: column '{column}' holds {', '.join(bad[:5])}; "
            "only train and test are allowed"
        )
    check_split_sizes(
        int((labels == "test").sum()),
        int((labels == "train").sum()),
        f"split=by_column (column '{column}')",
    )
    return labels.astype(object)


def user_split(table: pd.DataFrame, cfg: Any) -> np.ndarray | None:
    """``train``/``test`` label per row of the user's table, or None for ``split=none``."""
    if cfg.split == "none":
        return None
    if cfg.split == "random":
        return assign_split(len(table), float(cfg.test_fraction), int(cfg.seed), "split=random")
    field = "pattern" if cfg.split == "by_trajectory" else "split"
    column = str(getattr(cfg.columns, field))
    if column not in table.columns:
        raise UserError(
            f"columns.{field}: the file has no column {column} (it has: "
            f"{', '.join(map(str, table.columns))})"
        )
    if cfg.split == "by_trajectory":
        return _by_trajectory(table[column], cfg)
    return _by_column(table[column], column)
