"""Typed schema of the training-data collection (Hydra group ``collection``)."""

from __future__ import annotations

from dataclasses import dataclass, field


@dataclass
class CollectionConfig:
    """Circles in x-y with a sinusoidal z, driven in position through the approximate
    model's inverse kinematics (paper IV-A-1)."""

    source: str = "simulation"
    """``simulation`` drives the backend along the circles below."""
    n_samples: int = 11500
    """Recorded samples in total, split evenly over the circles [-]."""
    sample_period: float = 0.02
    """Time between recorded samples, also the command period of the collection [s]."""
    radii: list[float] = field(default_factory=lambda: [0.013, 0.015, 0.017])
    """Radii of the circles, followed one after the other [m]."""
    center: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.045])
    """Centre of the circles in the base frame [m]."""
    z_amplitude: float = 0.003
    """Amplitude of the sinusoidal z oscillation [m]."""
    z_periods_per_circle: float = 5.0
    """Number of z oscillation periods during one circle [-]."""
    approach_duration: float = 3.0
    """Unrecorded move from the home posture to the first point, and between circles [s]."""
    test_fraction: float = 0.3
    """Point-wise share of samples in the test split [-]."""
