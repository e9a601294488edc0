"""The measurement noise an imported dataset records: given, estimated or to be learned.

The tip noise of a user's robot is never a default. It is, in this order:

* ``given``: ``noise.tip_position_std_xyz`` (per axis) or ``noise.tip_position_std`` [m];
* ``repeats``: estimated from repeated postures of the training rows (rows whose motor
  positions all lie within ``noise.repeat_tolerance`` of each other form a group): the
  pooled within-group variance per axis, s² = Σ_g Σ_i (p_gi − p̄_g)² / (N − G) over the N
  rows of the G groups, when N − G ≥ ``noise.min_repeat_dof``;
* ``learn``: neither, so ``train-bnn`` learns β⁻¹ per axis (``learn_noise``).

The torque noise is given (``noise.motor_torque_std`` [N·m]) or learned: a torque depends
on the velocity and acceleration as well as on the posture, so repeated postures say
nothing about it. The manifest's ``noise`` holds the values (SI, None when to be learned)
and ``noise_sources`` how each was obtained.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

GIVEN, REPEATS, LEARN = "given", "repeats", "learn"
"""How a recorded noise std was obtained."""


@dataclass(frozen=True)
class RepeatNoise:
    """The pooled within-group std of the tips at repeated postures.

    ``std``: (3,) [m], None when there are too few repeats; ``n_groups`` G and ``n_rows``
    N of the repeat groups; ``dof`` = N − G degrees of freedom of the estimate."""

    std: np.ndarray | None
    n_groups: int
    n_rows: int
    dof: int


def repeat_groups(postures: np.ndarray, tolerance: float) -> np.ndarray:
    """Group label per row of ``postures`` (N, n) [rad or m], −1 for a row without repeat.

    Rows closer than ``tolerance`` on every motor are linked; a connected set of linked
    rows is a group when all its rows lie within ``tolerance`` of each other on every motor
    (its extent per motor ≤ ``tolerance``), so a slow motion sampled in small steps is not
    taken for one repeated posture. Groups are numbered 0, 1, … in order of first row."""
    n = len(postures)
    labels = np.full(n, -1, dtype=np.int64)
    if n < 2:
        return labels
    # exact duplicates first (a robot resting logs many), then links between the distinct
    unique, inverse = np.unique(postures, axis=0, return_inverse=True)
    inverse = inverse.reshape(-1)
    m = len(unique)
    pairs = cKDTree(unique).query_pairs(r=tolerance, p=np.inf, output_type="ndarray")
    graph = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(m, m))
    n_comp, of_unique = connected_components(graph, directed=False)
    component = of_unique[inverse]
    low = np.full((n_comp, postures.shape[1]), np.inf)
    high = np.full((n_comp, postures.shape[1]), -np.inf)
    np.minimum.at(low, of_unique, unique)
    np.maximum.at(high, of_unique, unique)
    sizes = np.bincount(component, minlength=n_comp)
    kept = (sizes >= 2) & np.all(high - low <= tolerance, axis=1)
    keep_row = kept[component]
    _, first = np.unique(component[keep_row], return_index=True)
    order = component[keep_row][np.sort(first)]  # components in order of first row
    number = np.full(n_comp, -1, dtype=np.int64)
    number[order] = np.arange(len(order))
    labels[keep_row] = number[component[keep_row]]
    return labels


def pooled_std(tips: np.ndarray, labels: np.ndarray, min_dof: int) -> RepeatNoise:
    """Pooled within-group std per axis of ``tips`` (N, 3) [m] over the groups of
    ``labels`` (−1: no group); ``std`` None when the degrees of freedom are < ``min_dof``."""
    grouped = labels >= 0
    ids = labels[grouped]
    n_rows = int(grouped.sum())
    n_groups = int(len(np.unique(ids)))
    dof = n_rows - n_groups
    if n_groups == 0 or dof < min_dof:
        return RepeatNoise(None, n_groups, n_rows, dof)
    values = tips[grouped]
    counts = np.bincount(ids)[:, None]
    means = np.zeros((counts.shape[0], values.shape[1]))
    np.add.at(means, ids, values)
    means /= np.maximum(counts, 1)
    ss = ((values - means[ids]) ** 2).sum(axis=0)
    return RepeatNoise(np.sqrt(ss / dof), n_groups, n_rows, dof)


def _given_tip(noise: Any) -> list[float] | float | None:
    per_axis = [float(v) for v in noise.tip_position_std_xyz]
    if per_axis:
        return per_axis
    return None if noise.tip_position_std is None else float(noise.tip_position_std)


def tip_noise(
    noise: Any, postures: np.ndarray, tips: np.ndarray, rows: str
) -> tuple[list[float] | float | None, dict[str, Any]]:
    """The tip noise std [m] to record (None: to be learned) and its source record.

    ``noise``: the ``noise`` config of ``import-data``; ``postures`` (N, n) [rad or m] and
    ``tips`` (N, 3) [m] the rows the estimate may use, described by ``rows`` (e.g.
    ``"train split"``)."""
    given = _given_tip(noise)
    if given is not None:
        return given, {"source": GIVEN}
    record: dict[str, Any] = {
        "tolerance": float(noise.repeat_tolerance),
        "min_dof": int(noise.min_repeat_dof),
        "rows_searched": rows,
    }
    if noise.from_repeats:
        labels = repeat_groups(postures, float(noise.repeat_tolerance))
        found = pooled_std(tips, labels, int(noise.min_repeat_dof))
        record.update(groups=found.n_groups, rows=found.n_rows, dof=found.dof)
        if found.std is not None:
            return found.std.tolist(), {"source": REPEATS, **record}
    return None, {"source": LEARN, "from_repeats": bool(noise.from_repeats), **record}


def torque_noise(noise: Any, has_torques: bool) -> tuple[float | None, dict[str, Any] | None]:
    """The torque noise std [N·m] to record (None: to be learned) and its source record
    (None when the file has no torque columns)."""
    if not has_torques:
        return None, None
    if noise.motor_torque_std is not None:
        return float(noise.motor_torque_std), {"source": GIVEN}
    return None, {"source": LEARN}


def describe_source(source: dict[str, Any]) -> str:
    """How a recorded noise was obtained, in words (e.g. ``estimated at import from 40
    repeated postures (200 rows of the train split, tolerance 1e-06)``)."""
    kind = source.get("source")
    if kind == GIVEN:
        return "given at import"
    if kind == REPEATS:
        return (
            f"estimated at import from {source['groups']} repeated postures "
            f"({source['rows']} rows of the {source['rows_searched']}, tolerance "
            f"{source['tolerance']:g})"
        )
    if kind == LEARN:
        if not source.get("from_repeats", True):
            return "not given at import (repeated postures not searched: noise.from_repeats=false)"
        if not source.get("groups"):
            return f"not given at import, no repeated postures in the {source['rows_searched']}"
        groups = int(source["groups"])
        return (
            f"not given at import, {groups} repeated posture{'s' if groups != 1 else ''} too "
            f"few to estimate it ({source['dof']} degrees of freedom < "
            f"noise.min_repeat_dof={source['min_dof']})"
        )
    return str(kind)


def import_line(std: list[float] | float | None, source: dict[str, Any]) -> str:
    """The console line of ``import-data`` about the tip noise it recorded."""
    if std is None:
        return f"tip noise: to be learned by train-bnn ({describe_source(source)})"
    return f"tip noise: {format_std(std, 1e3, 'mm')} (x, y, z), {describe_source(source)}"


def format_std(std: list[float] | float | None, scale: float, unit: str) -> str:
    """A recorded std for a console line, e.g. ``3.5, 5.2, 0.35 mm``."""
    if std is None:
        return "unknown"
    values = std if isinstance(std, list | tuple) else [std]
    return ", ".join(f"{float(v) * scale:.3g}" for v in values) + f" {unit}"
