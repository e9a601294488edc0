"""Typed schema of the training-data collection (Hydra group ``collection``)."""

from __future__ import annotations

from dataclasses import dataclass

from himpc_cli.config.constraints import checked


@dataclass
class CollectionConfig:
    """Circles in x-y with a sinusoidal z, driven in position through the approximate
    model's inverse kinematics (paper IV-A-1)."""

    source: str = checked("simulation", choices=("simulation",))
    """``simulation`` drives the backend along the circles below."""
    n_samples: int = checked(11500, ge=1)
    """Recorded samples in total, split evenly over the circles [-]."""
    sample_period: float = checked(0.02, gt=0.0)
    """Time between recorded samples, also the command period of the collection [s]."""
    radii: list[float] = checked(factory=lambda: [0.013, 0.015, 0.017], min_length=1, gt=0.0)
    """Radii of the circles, followed one after the other [m]."""
    center: list[float] = checked(factory=lambda: [0.0, 0.0, 0.0475], lengths=(3,))
    """Centre of the circles in the base frame [m]."""
    z_amplitude: float = checked(0.003, ge=0.0)
    """Amplitude of the sinusoidal z oscillation [m]."""
    z_periods_per_circle: float = checked(5.0, ge=0.0)
    """Number of z oscillation periods during one circle [-]."""
    approach_duration: float = checked(3.0, ge=0.0)
    """Unrecorded move from the home posture to the first point, and between circles [s]."""
    test_fraction: float = checked(0.3, gt=0.0, lt=1.0)
    """Point-wise share of samples in the test split [-]."""


@dataclass
class CoverCollectionConfig(CollectionConfig):
    """A collection that covers the tracking task on purpose (option ``cover``).

    Instead of the paper's circles, the tip follows the reference paths of the tracking
    experiments (``paths``, the presets of ``himpc_cli/control/config.py``; home-start
    paths also the way from home, a quintic in motor space from θ = 0 to the first
    posture). The approximate model's IK moves the TRUE tip off the references, so the
    commands are corrected from pilot passes on the backend: run them, measure the tip of
    every sample, step each command by the measured miss through the approximate
    Jacobian (``pilot_iterations`` times; the measured tip only, never the true kinematic
    model). Every path is run once on the posture-optimal postures (coverage pass) and
    ``excitation_passes`` times with the posture moved along the self-motions: the null
    space of the approximate model's tip Jacobian, with an amplitude of
    ``excitation_amplitude`` standard deviations of the coverage postures per motor. The
    inherited circle fields (``radii``, ``center``, ``z_amplitude``,
    ``z_periods_per_circle``, ``approach_duration``) are not used. Method:
    ``himpc_cli/collection/cover.py``.

    Sample budget: ``n_samples`` recorded samples in total, ``coverage_share`` of them in
    the coverage passes (``home_share`` of a home-start path's on its way from home) and
    the rest in the excitation passes, split evenly over the paths and passes; the
    simulated duration of a backend run is ``n_samples · sample_period`` recorded plus the
    unrecorded moves between passes and across IK branch jumps, and the collection makes
    ``pilot_iterations + 1`` runs (the last one is recorded).
    """

    n_samples: int = checked(6000, ge=1)
    """Recorded samples in total, split over the passes (see the class docstring) [-]."""
    paths: list[str] = checked(factory=lambda: ["circle", "square", "circle10"], min_length=1)
    """Tracking paths to cover: names of ``path`` config options, as ``track`` takes them
    (``circle``, ``square``, ``polygon``, ..., or the user's own from ``--config-dir``)."""
    record_bridges: bool = False
    """Record the motor-space moves that bridge an IK branch jump inside a pass (on top of
    ``n_samples``; their tips are off the reference): the data then hold the postures a
    controller following the branch change passes through."""
    home_share: float = checked(0.15, ge=0.0, le=1.0)
    """Home-start paths: share of the coverage pass's samples recorded on the way from
    home, a quintic in motor space from θ = 0 to the pass's first posture [-]."""
    coverage_share: float = checked(0.4, ge=0.0, le=1.0)
    """Share of ``n_samples`` recorded on the posture-optimal coverage passes [-]; the
    rest goes to the self-motion excitation passes."""
    excitation_passes: int = checked(2, ge=0)
    """Passes per path with the posture moved along the self-motions [-] (0: none)."""
    excitation_amplitude: float = checked(3.0, ge=0.0)
    """Peak of each of the two null-space excitation components, in standard deviations
    of the coverage postures (per motor, over all coverage passes) [-]."""
    excitation_periods: list[float] = checked(factory=lambda: [3.0, 4.0], lengths=(2,), ge=0.0)
    """Periods of the two null-space components per excitation pass [-] (a Lissajous
    figure in the 2-D null space; different values fill it); the k-th excitation pass
    shifts their phases by k/excitation_passes of a period."""
    excitation_ramp: float = checked(0.1, ge=0.0, le=0.5)
    """Share of an excitation pass over which the amplitude ramps in and out (sin²), so
    each pass starts and ends on the coverage postures [-]."""
    pilot_iterations: int = checked(3, ge=0)
    """Corrections from pilot passes on the backend before the recorded run [-] (0: no
    correction; the commands are then the approximate IK of the references)."""
    transition_speed: float = checked(0.3, gt=0.0, le=1.0)
    """Unrecorded motor-space moves between passes: peak speed as a fraction of the motor
    velocity bounds [-]."""


@dataclass
class CirclesXYCollectionConfig(CollectionConfig):
    """The training circles with only some tip coordinates controlled (option ``real``,
    paper IV-B-1: "in order to avoid damages in the system, the z component is not
    controlled"). The approximate model's IK fixes the ``controlled_axes`` of every
    target and leaves the others to the posture cost; ``center[2]``, ``z_amplitude`` and
    ``z_periods_per_circle`` still define the targets' z but it is not imposed when z is
    free."""

    controlled_axes: list[int] = checked(factory=lambda: [0, 1], min_length=1, choices=(0, 1, 2))
    """Tip coordinates the IK imposes (0 = x, 1 = y, 2 = z), increasing [-]."""
