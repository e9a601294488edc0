"""Input validation for BNN training and prediction data (one-line ``ValueError`` messages)."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from .spec import BNNSpec, TrainConfig

MAX_ROWS_SHOWN = 5


def as_matrix(a: object, what: str) -> np.ndarray:
    """``a`` as a float64 2-D array (a 1-D array becomes one column)."""
    try:
        arr = np.asarray(a, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{what} is not numeric: {exc}") from None
    if arr.ndim == 1:
        arr = arr[:, None]
    if arr.ndim != 2:
        raise ValueError(f"{what} must be 2-D (samples, columns), got shape {arr.shape}")
    return arr


def check_finite(a: np.ndarray, what: str, names: Sequence[str] | None = None) -> None:
    """Raise ``ValueError`` naming the first column with NaN/inf and its first bad rows.

    Args:
        a: (N, C) array.
        what: label used in the message, e.g. ``"X"`` or ``"dataset column"``.
        names: optional column names (length C).
    """
    bad = ~np.isfinite(a)
    if not bad.any():
        return
    col = int(np.argmax(bad.any(axis=0)))
    rows = np.flatnonzero(bad[:, col])
    label = f"column {col}" + (f" ({names[col]!r})" if names is not None else "")
    kinds = []
    vals = a[rows, col]
    if np.isnan(vals).any():
        kinds.append("NaN")
    if np.isinf(vals).any():
        kinds.append("inf")
    shown = ", ".join(str(int(r)) for r in rows[:MAX_ROWS_SHOWN])
    more = f" (+{rows.size - MAX_ROWS_SHOWN} more)" if rows.size > MAX_ROWS_SHOWN else ""
    n_cols = int(bad.any(axis=0).sum())
    others = f"; {n_cols - 1} other column(s) also bad" if n_cols > 1 else ""
    raise ValueError(
        f"{what} {label} has {'/'.join(kinds)} values in {rows.size} row(s): "
        f"rows {shown}{more}{others}"
    )


def check_xy(x: object, y: object, spec: BNNSpec) -> tuple[np.ndarray, np.ndarray]:
    """Validate training inputs/targets against the spec; returns float64 (N, n_in), (N, E)."""
    xa = as_matrix(x, "X")
    ya = as_matrix(y, "Y")
    if xa.shape[1] != spec.n_inputs:
        raise ValueError(f"X has {xa.shape[1]} columns, spec expects n_inputs={spec.n_inputs}")
    if ya.shape[1] != spec.n_networks:
        raise ValueError(f"Y has {ya.shape[1]} columns, spec expects n_networks={spec.n_networks}")
    if xa.shape[0] != ya.shape[0]:
        raise ValueError(f"X has {xa.shape[0]} rows but Y has {ya.shape[0]}")
    check_finite(xa, "X", spec.input_names)
    check_finite(ya, "Y", spec.output_names)
    return xa, ya


def split_sizes(n: int, cfg: TrainConfig) -> tuple[int, int]:
    """(n_train, n_val) for the early-stopping split; ``ValueError`` if too few samples."""
    n_val = round(n * cfg.val_fraction)
    n_train = n - n_val
    if n_val < cfg.min_val_samples or n_train < cfg.min_train_samples:
        need = max(
            int(np.ceil(cfg.min_val_samples / cfg.val_fraction)),
            int(np.ceil(cfg.min_train_samples / (1.0 - cfg.val_fraction))),
        )
        raise ValueError(
            f"too few samples for the validation split: {n} given, need at least {need} "
            f"(val_fraction={cfg.val_fraction}, min_val_samples={cfg.min_val_samples}, "
            f"min_train_samples={cfg.min_train_samples})"
        )
    return n_train, n_val


def check_inputs(x: object, n_inputs: int, names: Sequence[str] | None = None) -> np.ndarray:
    """Validate prediction inputs: float64 (N, n_inputs), finite."""
    xa = as_matrix(x, "X")
    if xa.shape[1] != n_inputs:
        raise ValueError(f"X has {xa.shape[1]} columns, model expects {n_inputs} inputs")
    check_finite(xa, "X", names)
    return xa
