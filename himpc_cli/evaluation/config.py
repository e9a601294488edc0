"""Typed options of the out-of-distribution tests of ``evaluate-model`` (issue 8 §2)."""

from __future__ import annotations

from dataclasses import dataclass

from himpc_cli.config.constraints import checked

PAPER_TESTS = ("auto", "on", "off")
"""Values of ``paper_tests``: ``auto`` runs the held-out-curve and self-motion tests for data
collected by ``himpc collect`` (the paper's simulated or emulated robot) and skips them for
imported data; ``on`` runs them as configured; ``off`` never."""


@dataclass
class HeldoutConfig:
    """Held-out-curve test: retrain the kinematic group on the train-split rows of the
    other collection circles of the model's training dataset and test on every row of one
    circle (never on the evaluation dataset's rows)."""

    trajectory: int | None = checked(2, ge=0)
    """Index (dataset column ``trajectory``) of the circle held out; ``null`` disables the
    test. The circles of ``collection=circles`` are 0, 1, 2 (radii 13, 15, 17 mm)."""


@dataclass
class SelfMotionConfig:
    """Self-motion test: from data postures, move along the null space of the robot's TRUE
    tip Jacobian (true tip fixed) and watch the BNN's true error and σ_P grow with the
    distance from the data."""

    enabled: bool = True
    """Run the test (needs the robot description of the model's lineage)."""
    n_postures: int = checked(20, ge=1)
    """Start postures, a seeded sample of the train split [-]."""
    length: float = checked(10.0, gt=0.0)
    """Arc length of each scan direction (both are scanned), in data-std units of θ
    (θ_i / std_i of the training postures) [-]; a scan stops early at a motor bound."""
    step: float = checked(0.25, gt=0.0)
    """Arc length of one scan step, same units [-]."""
    seed: int = checked(0, ge=0)
    """Seed of the start postures and of each scan's direction in the null space [-]."""
    bin_edges: list[float] = checked(
        factory=lambda: [0.0, 0.5, 1.0, 2.0, 3.0, 5.0, 8.0, 12.0], min_length=1, ge=0.0
    )
    """Edges of the distance bins of the table [data stds]; the last bin is open-ended."""


@dataclass
class TargetsConfig:
    """Where a posture counts as off the data for the σ/error target."""

    off_data_distance: float = checked(3.0, ge=0.0)
    """Nearest-neighbour distance to the training postures above which a posture is off
    the data [data stds of θ]."""


@dataclass
class GPBaselineConfig:
    """ARD Gaussian-process baseline rows beside the BNN (``evaluation/gp_baseline.py``),
    fitted on the model's training rows."""

    enabled: bool | None = None
    """Fit and report the baseline; null: for data collected by ``himpc collect`` only (off
    for data imported with ``import-data``, where it would take most of the evaluation)."""
    groups: list[str] = checked(factory=lambda: ["kinematic"], choices=("kinematic", "dynamic"))
    """Model groups that get a baseline (``kinematic``, ``dynamic``)."""
    max_train_rows: int = checked(2000, ge=1)
    """Largest number of training rows the GP posterior is conditioned on (a seeded
    subset above it) [rows]."""
    all_rows: bool | None = None
    """Condition the GP on every training row (a sparse GP with ``max_train_rows`` inducing
    rows beyond that many rows) instead of a seeded subset of ``max_train_rows``; null:
    for data imported with ``import-data`` only."""
    hyper_rows: int = checked(400, ge=1)
    """Training rows (a seeded subset) the hyper-parameters (length scales, amplitude,
    noise) are fitted on by maximum marginal likelihood; each optimiser step costs their
    cube [rows]."""
    restarts: int = checked(0, ge=0)
    """Extra random restarts of the marginal-likelihood optimiser [-]."""
    seed: int = checked(0, ge=0)
    """Seed of the subset and of the restarts [-]."""
