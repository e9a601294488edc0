"""Typed schemas of the column mapping, units, noise and split of ``himpc import-data``
(the stage schema is ``ImportStageConfig`` in ``schema.py``)."""

from __future__ import annotations

from dataclasses import dataclass, field

from himpc_cli.config.constraints import checked

SPLITS = ("none", "random", "by_trajectory", "by_column")
"""Values of ``split``: no split (all rows serve training or evaluation), point-wise at
random, whole motion patterns (``columns.pattern``) held out, or as a column of the file
says (``columns.split``)."""
MOTOR_QUANTITIES = ("angle", "length")
"""What the motor columns hold: motor angles or tendon (or other linear) displacements."""


@dataclass
class ImportColumns:
    """Which columns of the user's file hold what (names as in the file's header).

    The mapped columns are stored under the contract names below AND under their own
    names (converted to SI), so ``bnn.*.inputs``/``targets`` regexes may use either."""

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
    pattern: str | None = None
    """Optional column naming the motion pattern (or trajectory) of each row; becomes the
    integer ``trajectory`` (codes in order of first appearance, recorded in the manifest)
    and is kept under its own name. Needed by ``split=by_trajectory``."""
    split: str | None = None
    """Optional column holding ``train``/``test`` per row; needed by ``split=by_column``."""


@dataclass
class ImportUnits:
    """Factors converting the file's units to SI, named for what they convert
    (value_SI = factor · value_file); each must be > 0."""

    motor: str = checked("angle", choices=MOTOR_QUANTITIES)
    """What the motor columns hold: ``angle`` (converted by ``angle_to_rad``) or
    ``length``, e.g. tendon displacements (converted by ``length_to_m``)."""
    angle_to_rad: float = checked(1.0, gt=0.0)
    """Angle factor to rad (0.017453292519943295 for degrees)."""
    length_to_m: float = checked(1.0, gt=0.0)
    """Length factor to m (0.001 for millimetres): the tip, the approximate tip and
    length-valued motor columns."""
    torque_to_nm: float = checked(1.0, gt=0.0)
    """Torque factor to N·m (0.001 for mN·m)."""
    time_to_s: float = checked(1.0, gt=0.0)
    """Time factor to s (0.001 for ms); motor velocities are read in the motor columns'
    unit per the file's time unit."""


@dataclass
class ImportNoise:
    """Measurement noise of the logged data, SI: the BNN likelihood variance β⁻¹. Never a
    default: given here, else (tip) estimated from repeated postures of the training rows,
    else learned by ``train-bnn`` (``collection/import_noise.py``); the dataset records
    which (``noise_sources``)."""

    tip_position_std: float | None = checked(None, gt=0.0)
    """Std of the tip measurement on every axis [m]; null: not given (estimated from
    repeated postures, else learned)."""
    tip_position_std_xyz: list[float] = checked(factory=list, lengths=(0, 3), gt=0.0)
    """Per-axis stds x, y, z [m] for an anisotropic sensor or robot; overrides the scalar
    when given (3 values)."""
    from_repeats: bool = True
    """When no tip std is given, estimate it from repeated postures (if the training rows
    hold enough); false: leave it to be learned."""
    repeat_tolerance: float = checked(1.0e-6, ge=0.0)
    """Two rows are at the same posture when every motor position differs by at most this,
    in the motor columns' SI unit (rad for ``units.motor=angle``, m for ``length``); raise
    it for measured (not commanded) motor positions [rad or m]."""
    min_repeat_dof: int = checked(30, ge=1)
    """Fewest degrees of freedom (rows in repeat groups minus groups) of an estimate; with
    fewer the tip noise is learned [-]."""
    motor_torque_std: float | None = checked(None, gt=0.0)
    """Std of the torque measurement [N·m]; null: not given (learned)."""
