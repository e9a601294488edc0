"""Typed schemas of the column mapping and units of ``himpc import-data`` (the stage
schema is ``ImportStageConfig`` in ``schema.py``)."""

from __future__ import annotations

from dataclasses import dataclass, field


@dataclass
class ImportColumns:
    """Which columns of the user's file hold what (names as in the file's header)."""

    motors: list[str] = field(default_factory=list)
    """Motor (or tendon) positions, one column per actuator; become ``theta_{i}``."""
    motor_velocities: list[str] = field(default_factory=list)
    """Optional actuator velocities, same order; become ``theta_dot_{i}``."""
    tip: list[str] = field(default_factory=list)
    """Measured tip position x, y, z; become ``p_x``, ``p_y``, ``p_z``."""
    torques: list[str] = field(default_factory=list)
    """Optional actuator torques, same order as ``motors``; become ``tau_{i}``."""
    approx_tip: list[str] = field(default_factory=list)
    """Optional tip x, y, z of the user's approximate model; become ``p_app_*`` (then the
    kinematic networks learn the residual, as for the Micro-IGES)."""
    time: str | None = None
    """Optional time column; becomes ``t`` (else the row index times 1 s)."""


@dataclass
class ImportUnits:
    """Factors converting the file's units to SI (value_SI = factor * value_file)."""

    motors: float = 1.0
    """Motor position factor to rad (e.g. 0.017453292519943295 for degrees)."""
    motor_velocities: float = 1.0
    """Motor velocity factor to rad/s."""
    tip: float = 1.0
    """Tip position factor to m (e.g. 0.001 for millimetres)."""
    torques: float = 1.0
    """Torque factor to N·m (e.g. 0.001 for mN·m)."""
    time: float = 1.0
    """Time factor to s."""
