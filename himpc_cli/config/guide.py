"""Typed schema of the uncertainty-guided data rounds (Hydra group ``guide``, stage
``himpc guide``: ``himpc_cli/stages/guide.py``)."""

from __future__ import annotations

from dataclasses import dataclass

from himpc_cli.config.constraints import checked


@dataclass
class GuideConfig:
    """How each round picks the high-σ_P postures of its run and excites around them."""

    rounds: int = checked(2, ge=1)
    """K: data rounds after the starting model (round 0); each adds samples, retrains and
    tracks again [-]."""
    samples_per_round: int = checked(600, ge=2)
    """Recorded samples of each round's excitation, split over the centres [-]."""
    centres: int = checked(6, ge=1)
    """Postures excited per round: the highest-σ_P step of each of this many equal parts
    (in time) of the selected steps [-]."""
    share: float = checked(0.25, gt=0.0, le=1.0)
    """Share of the run's tracking steps, those of highest ‖σ_P‖, the centres are picked
    from [-]."""
    amplitude: float = checked(0.3, gt=0.0, le=2.0)
    """Peak of the self-motion and of the posture perturbation around a centre, in units
    of the per-motor standard deviation of the parent dataset's postures [-]."""
    periods: list[float] = checked(factory=lambda: [1.0, 2.0, 3.0], min_length=1, gt=0.0)
    """Sine periods per centre of the excitation components: the self-motion directions
    (n − 3 of them), then the tip-moving perturbation (the last entry is reused) [-]."""
    sample_period: float = checked(0.1, gt=0.0)
    """Command and recording period of the excitation [s] (a centre's excitation lasts
    its samples times this)."""
    transition_speed: float = checked(0.05, gt=0.0, le=1.0)
    """Peak speed of the unrecorded moves between centres, share of the velocity bounds
    [-]."""
    test_fraction: float = checked(0.3, gt=0.0, lt=1.0)
    """Share of the new samples in the test split [-]."""
    dry_run: bool = False
    """Plan round 1 only and list its postures; nothing moves, nothing is stored. Plans from
    ``run`` or, if null, the stored round-0 run of this config (a ``himpc track`` with the
    same settings made it)."""
    run: str | None = None
    """Dry run only: a stored track run of ``model`` to plan from (id, prefix, latest)."""
