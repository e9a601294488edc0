"""Selecting a network group's inputs and targets from a dataset frame."""

from __future__ import annotations

import re
from dataclasses import dataclass

import numpy as np
import pandas as pd

from himpc_cli.bnn.stage_config import NetworkGroupConfig
from himpc_cli.errors import UserError


def match_columns(frame_columns: list[str], patterns: list[str]) -> list[str]:
    """Columns fully matching each pattern, pattern by pattern, in the frame's order."""
    out: list[str] = []
    for pattern in patterns:
        regex = re.compile(pattern)
        out += [c for c in frame_columns if regex.fullmatch(c) and c not in out]
    return out


@dataclass(frozen=True)
class GroupColumns:
    """The dataset columns a group learns from: x = inputs, y = targets − baseline."""

    inputs: list[str]
    targets: list[str]
    baseline: list[str]

    def to_dict(self) -> dict[str, list[str]]:
        return {"inputs": self.inputs, "targets": self.targets, "baseline": self.baseline}


def resolve_columns(
    name: str, group: NetworkGroupConfig, columns: list[str], aliases: dict[str, str] | None = None
) -> GroupColumns | None:
    """The group's columns in a frame; None if it has no targets and is optional.

    ``aliases`` maps a file's own column names to the contract columns they duplicate
    (``import-data``); a column used as input and as target (or as its baseline), under
    either name, is leakage and a UserError."""
    listing = f"(columns: {', '.join(columns)})"
    targets = match_columns(columns, group.targets)
    if not targets:
        if group.required:
            raise UserError(
                f"bnn.{name}.targets: no column of the dataset matches "
                f"{list(group.targets)} {listing}"
            )
        return None
    inputs = match_columns(columns, group.inputs)
    if not inputs:
        raise UserError(
            f"bnn.{name}.inputs: no column of the dataset matches {list(group.inputs)} {listing}"
        )
    baseline = match_columns(columns, group.baseline)
    if baseline and len(baseline) != len(targets):
        raise UserError(
            f"bnn.{name}.baseline: {len(baseline)} columns {baseline} for "
            f"{len(targets)} targets {targets}"
        )
    canon = aliases or {}
    outputs = {canon.get(c, c): c for c in targets + baseline}
    leaked = [c for c in inputs if canon.get(c, c) in outputs]
    if leaked:
        pairs = ", ".join(
            f"'{c}'"
            + (f" (= '{outputs[canon.get(c, c)]}')" if outputs[canon.get(c, c)] != c else "")
            for c in leaked
        )
        raise UserError(
            f"bnn.{name}.inputs: column(s) {pairs} also used as target "
            f"(leakage); inputs {list(group.inputs)} must not match "
            "target or baseline columns"
        )
    return GroupColumns(inputs, targets, baseline)


def check_columns_present(frame: pd.DataFrame, columns: GroupColumns, what: str) -> None:
    """UserError if the frame lacks a column the model was trained on."""
    missing = [
        c for c in columns.inputs + columns.targets + columns.baseline if c not in frame.columns
    ]
    if missing:
        raise UserError(
            f"{what}: the dataset has no column(s) {', '.join(missing)} that the "
            "model was trained on (different robot or data layout)"
        )


def finite_rows(frame: pd.DataFrame, columns: list[str], what: str, drop: bool) -> np.ndarray:
    """Mask of rows whose ``columns`` are finite; UserError naming the first bad column and
    rows unless ``drop``."""
    values = frame[columns].to_numpy(dtype=float)
    good = np.all(np.isfinite(values), axis=1)
    if not drop and not good.all():
        bad_col = columns[int(np.argmax(~np.all(np.isfinite(values), axis=0)))]
        rows = frame.index[~np.isfinite(frame[bad_col].to_numpy(dtype=float))][:5]
        raise UserError(
            f"{what}: column '{bad_col}' has NaN/inf values (first rows "
            f"{rows.tolist()}); clean the data or set drop_nonfinite=true"
        )
    return good


def group_arrays(frame: pd.DataFrame, columns: GroupColumns) -> tuple[np.ndarray, np.ndarray]:
    """x (N, n_in) and y = targets − baseline (N, E) of a group."""
    x = frame[columns.inputs].to_numpy(dtype=float)
    y = frame[columns.targets].to_numpy(dtype=float)
    if columns.baseline:
        y = y - frame[columns.baseline].to_numpy(dtype=float)
    return x, y
