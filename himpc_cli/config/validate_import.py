"""Semantic checks of the ``import-data`` config (the column mapping, units, noise and
split), run before the file is read; every failure is a ``UserError`` naming the field."""

from __future__ import annotations

from typing import Any

from himpc_cli.config.import_data import MOTOR_QUANTITIES, SPLITS
from himpc_cli.errors import UserError

UNIT_FACTORS = ("angle_to_rad", "length_to_m", "torque_to_nm", "time_to_s")
"""The unit factors of ``units`` (each must be finite and > 0)."""
MAPPED_FIELDS = (
    "motors",
    "motor_velocities",
    "tip",
    "torques",
    "approx_tip",
    "time",
    "pattern",
    "split",
)
"""Fields of ``columns`` naming file columns."""


def mapped_columns(columns: Any) -> list[tuple[str, str]]:
    """(field, file column) of every mapped column, in field order."""
    out: list[tuple[str, str]] = []
    for name in MAPPED_FIELDS:
        value = getattr(columns, name)
        if value is None:
            continue
        names = [value] if isinstance(value, str) else list(value)
        out += [(name, str(n)) for n in names]
    return out


def check_mapped_once(columns: Any) -> None:
    """UserError naming a file column (or pattern) that ``columns`` maps twice."""
    seen: dict[str, str] = {}
    for field, column in mapped_columns(columns):
        if column in seen:
            where = (
                f"columns.{field}"
                if seen[column] == field
                else f"columns.{seen[column]} and columns.{field}"
            )
            raise UserError(f"{where}: column '{column}' is mapped twice")
        seen[column] = field


def check_import(cfg: Any) -> None:
    """Units: known motor quantity, factors > 0; noise: finite, > 0 where given, 3 per-axis
    values; columns: no file column mapped twice; split: a known mode with what it needs."""
    units = cfg.units
    if units.motor not in MOTOR_QUANTITIES:
        raise UserError(f"units.motor: {units.motor!r} is not one of {', '.join(MOTOR_QUANTITIES)}")
    for name in UNIT_FACTORS:
        value = getattr(units, name)
        if not (isinstance(value, int | float) and value > 0 and value < float("inf")):
            raise UserError(
                f"units.{name}: a unit factor must be a finite number > 0, got {value!r}"
            )
    noise = cfg.noise
    for name in ("tip_position_std", "motor_torque_std"):
        value = getattr(noise, name)
        if value is not None and not (value > 0 and value < float("inf")):
            raise UserError(f"noise.{name}: must be > 0 (SI) or null for unknown, got {value!r}")
    per_axis = list(noise.tip_position_std_xyz)
    if per_axis and (len(per_axis) != 3 or not all(0 < v < float("inf") for v in per_axis)):
        raise UserError(
            f"noise.tip_position_std_xyz: needs 3 stds > 0 [m] (x, y, z), got {per_axis}"
        )
    check_mapped_once(cfg.columns)
    if cfg.split not in SPLITS:
        raise UserError(f"split: {cfg.split!r} is not one of {', '.join(SPLITS)}")
    if cfg.split == "random" and not 0.0 < float(cfg.test_fraction) < 1.0:
        raise UserError(
            f"test_fraction: must be in (0, 1) for split=random, got "
            f"{cfg.test_fraction!r} (split=none imports without a test split)"
        )
    if cfg.split == "by_trajectory" and not cfg.columns.pattern:
        raise UserError("split=by_trajectory: name the motion-pattern column in columns.pattern")
    if cfg.split == "by_column" and not cfg.columns.split:
        raise UserError("split=by_column: name the column holding train/test in columns.split")
    if cfg.test_patterns and cfg.split != "by_trajectory":
        raise UserError(f"test_patterns: only used by split=by_trajectory (split is {cfg.split})")
