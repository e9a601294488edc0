"""Typed schemas of the backend (Hydra group ``backend``) and the measurement noise
(group ``noise``). SI units throughout."""

from __future__ import annotations

from dataclasses import dataclass, field

from himpc_cli.backends.defects import DefectsConfig
from himpc_cli.config.constraints import checked

BACKEND_KINDS = ("dart", "hardware")
"""Values of ``backend.kind`` (``backends/factory.py``): the DART simulation (also with
the defects of ``dart_real``) or the CANopen hardware backend."""


@dataclass
class NoiseConfig:
    """Zero-mean Gaussian noise added to the measurements (paper IV-A-1)."""

    tip_position_std: float = checked(1.0e-4, ge=0.0)
    """Standard deviation of the noise on each tip coordinate [m] (0.1 mm)."""
    motor_torque_std: float = checked(3.0e-2, ge=0.0)
    """Standard deviation of the noise on each motor torque [N·m]."""


@dataclass
class DartBackendConfig:
    """The simulated robot: a dartpy Skeleton of the true geometry, servoed per joint."""

    kind: str = checked("dart", choices=BACKEND_KINDS)
    """Backend selector; ``dart`` is the DART simulation."""
    time_step: float = checked(1.0e-3, gt=0.0, le=1.0e-3)
    """Internal forward-dynamics step [s]; at most 1 ms."""
    servo_stiffness: list[float] = checked(factory=lambda: [5.0e4] * 7, ge=0.0)
    """Proportional gain of each joint servo [N·m/rad] (integrated implicitly by DART:
    stable at any value; sets the tracking error ~ (gravity + friction torque) / gain)."""
    servo_damping: list[float] = checked(factory=lambda: [3.0e2] * 7, ge=0.0)
    """Derivative gain of each joint servo [N·m·s/rad] (acts on q̇_ref − q̇)."""


@dataclass
class DartRealBackendConfig(DartBackendConfig):
    """The DART robot with the real robot's defects (option ``dart_real``, paper IV-B):
    backlash and hysteresis in the transmission, an inexact drive position loop, the EM
    tracker's rate and the homing offset (``himpc_cli/backends/defects.py``)."""

    defects: DefectsConfig = field(default_factory=DefectsConfig)
    """Sizes of the defects; each 0 (or ``enabled: false``) switches it off."""
