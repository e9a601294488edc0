"""Per-motor conversion between drive units (counts, counts/s, ‰ of rated torque) and SI,
and the checks of the drive settings against the robot (one place for both sides)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from himpc_cli.errors import UserError
from himpc_cli.hardware.config import DrivesConfig
from himpc_cli.robot.model import RobotModel


def _per_motor(name: str, values: list[float], n: int) -> np.ndarray:
    if len(values) == 1:
        values = list(values) * n
    if len(values) != n:
        raise UserError(
            f"backend.drives.{name}: needs 1 or {n} entries (one per active "
            f"motor), got {len(values)}"
        )
    array = np.asarray(values, dtype=float)
    if not np.all(np.isfinite(array)) or np.any(array <= 0.0):
        raise UserError(
            f"backend.drives.{name}: every entry must be a positive number, got {list(values)}"
        )
    return array


@dataclass(frozen=True)
class DriveUnits:
    """Unit factors of the n drives, shapes (n,)."""

    rad_per_count: np.ndarray
    """θ per encoder count [rad/count] (= 2π / (counts_per_revolution · gear_ratio))."""
    newton_metre_per_unit: np.ndarray
    """θ-side torque per torque-actual unit [N·m/‰] (= gear_ratio · rated_torque / 1000)."""
    rated_torque: np.ndarray
    """Motor rated torque [N·m] (0x6076 holds it in mN·m)."""

    @classmethod
    def from_config(cls, cfg: DrivesConfig, robot: RobotModel) -> DriveUnits:
        """Factors from the config; raises ``UserError`` naming a bad field."""
        n = robot.n_motors
        cpr = _per_motor("counts_per_revolution", cfg.counts_per_revolution, n)
        gear = _per_motor("gear_ratio", cfg.gear_ratio, n)
        if cfg.rated_torque:
            rated = _per_motor("rated_torque", cfg.rated_torque, n)
            if not np.allclose(rated * 1e3, np.rint(rated * 1e3), rtol=0.0, atol=1e-6):
                raise UserError(
                    f"backend.drives.rated_torque: 0x6076 holds whole mN·m, got "
                    f"{list(cfg.rated_torque)} N·m"
                )
        else:  # the torque bounds, rounded up to whole mN·m
            rated = np.ceil(np.asarray(robot.torque_bounds, dtype=float) * 1e3 - 1e-9) / 1e3
        return cls(
            rad_per_count=2.0 * math.pi / (cpr * gear),
            newton_metre_per_unit=gear * rated / 1000.0,
            rated_torque=rated,
        )

    def to_counts(self, theta: np.ndarray) -> np.ndarray:
        """θ [rad] (n,) → nearest encoder counts (n,) int."""
        return np.rint(np.asarray(theta, float) / self.rad_per_count).astype(np.int64)

    def from_counts(self, counts: np.ndarray) -> np.ndarray:
        """Counts (n,) → θ [rad]; also counts/s → rad/s."""
        return np.asarray(counts, float) * self.rad_per_count

    def torque_to_units(self, tau: np.ndarray) -> np.ndarray:
        """θ-side torque [N·m] (n,) → torque actual value [‰ of rated], INTEGER16-saturated."""
        raw = np.rint(np.asarray(tau, float) / self.newton_metre_per_unit)
        return np.clip(np.nan_to_num(raw), -32768, 32767).astype(np.int64)

    def torque_from_units(self, raw: np.ndarray) -> np.ndarray:
        """Torque actual value [‰] (n,) → θ-side torque [N·m]."""
        return np.asarray(raw, float) * self.newton_metre_per_unit


def node_ids(cfg: DrivesConfig, n: int) -> list[int]:
    """The drives' node ids in motor order (default 1..n); raises ``UserError``."""
    ids = list(cfg.node_ids) if cfg.node_ids else list(range(1, n + 1))
    if len(ids) != n:
        raise UserError(
            f"backend.drives.node_ids: needs {n} ids (one per active motor), got {len(ids)}"
        )
    if any(not 1 <= i <= 127 for i in ids) or len(set(ids)) != n:
        raise UserError(f"backend.drives.node_ids: must be distinct ids in 1..127, got {ids}")
    return ids


def check_drives(cfg: DrivesConfig) -> None:
    """The mode, the timeouts and the PDO miss limit; raises ``UserError`` naming the
    field."""
    if cfg.mode not in ("csp", "pp"):
        raise UserError(f"backend.drives.mode: must be 'csp' or 'pp', got '{cfg.mode}'")
    for name in (
        "heartbeat_period",
        "heartbeat_timeout",
        "pdo_timeout",
        "sdo_timeout",
        "bringup_timeout",
    ):
        value = getattr(cfg, name)
        if not (math.isfinite(value) and value > 0.0):
            raise UserError(
                f"backend.drives.{name}: must be a positive number of seconds, got {value!r}"
            )
    limit = cfg.pdo_miss_limit
    if isinstance(limit, bool) or not isinstance(limit, int) or limit < 1:
        raise UserError(
            f"backend.drives.pdo_miss_limit: must be a whole number >= 1 (how "
            f"many pdo_timeout windows a drive has to answer a SYNC in), got "
            f"{limit!r}"
        )
    if cfg.heartbeat_timeout <= cfg.heartbeat_period:
        raise UserError(
            f"backend.drives.heartbeat_timeout: must exceed heartbeat_period "
            f"({cfg.heartbeat_period:g} s), got {cfg.heartbeat_timeout:g} s"
        )
    if cfg.heartbeat_period * 1000.0 > 65535:
        raise UserError("backend.drives.heartbeat_period: at most 65.535 s (0x1017 is in ms)")
