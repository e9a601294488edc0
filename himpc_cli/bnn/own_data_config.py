"""Config of the ``train-bnn`` defaults for imported data (``own_data``) and how they
change the ``bnn`` settings; what they do in training: ``himpc_cli/bnn/own_data.py``."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any

from himpc_cli.config.constraints import checked

from .stage_config import BNNConfig

MODES = ("auto", "on", "off")
"""Values of ``own_data.mode``."""
CALIBRATIONS = ("total", "epistemic")
"""Values of ``own_data.calibration``."""


@dataclass
class OwnDataSettings:
    """Defaults of ``train-bnn`` for imported data (see ``himpc_cli/bnn/own_data.py``)."""

    mode: str = checked("auto", choices=MODES)
    """``auto``: apply to datasets imported with ``import-data`` only (the paper's collected
    data keep the paper's settings); ``on``: every dataset; ``off``: never."""
    hidden_candidates: list[list[int]] = checked(
        factory=lambda: [[20], [64], [64, 64], [128, 128, 128]], ge=1
    )
    """Architectures to choose from where ``bnn.<group>.hidden_candidates`` is empty."""
    max_epochs: int = checked(2000, ge=1)
    """Epoch cap where ``bnn.train.max_epochs`` has its default (early stopping on the
    validation part ends training before it) [-]."""
    min_patterns: int = checked(3, ge=2)
    """Motion patterns (``trajectory`` values) the training rows need for the validation
    part to be whole patterns (``by_trajectory``, with ``refit``) [-]."""
    seeds: int = checked(3, ge=1)
    """Seeds trained per group (seed, seed+1, …): the spread and the calibration rows [-]."""
    calibrate: bool = True
    """Scale σ per output on the seeds' validation rows (``bnn/calibration.py``)."""
    calibration: str = checked("total", choices=CALIBRATIONS)
    """``total``: one scale of the whole σ per output; ``epistemic``: first a scale of the
    epistemic part (≥ 1: the model's error beyond the noise put where the posterior is
    unsure), then the whole σ for what remains."""
    calibration_level: float = checked(2.0, gt=0.0)
    """k of the ±kσ interval the calibration makes cover its nominal share [σ]."""
    laplace_max_params: int = checked(2000, ge=1)
    """Largest parameter count per network for which the Laplace posterior is fitted [-]."""


@dataclass(frozen=True)
class OwnDataPlan:
    """What ``own_data`` changed (``applied``: key → new value) and the settings."""

    settings: OwnDataSettings
    applied: dict[str, Any] = field(default_factory=dict)


def applies(settings: OwnDataSettings, imported: bool) -> bool:
    """Whether the own-data defaults apply to a dataset (``imported`` by ``import-data``)."""
    return settings.mode == "on" or (settings.mode == "auto" and imported)


def with_defaults(
    bnn: BNNConfig, settings: OwnDataSettings, n_patterns: int
) -> tuple[BNNConfig, OwnDataPlan]:
    """``bnn`` with the own-data defaults where it has the schema's defaults, and what
    was changed; ``n_patterns``: distinct ``trajectory`` values of the training rows (0:
    no such column)."""
    schema = BNNConfig()
    applied: dict[str, Any] = {}
    groups = {}
    for name in ("kinematic", "dynamic"):
        group = getattr(bnn, name)
        if not group.hidden_candidates:
            group = dataclasses.replace(
                group, hidden_candidates=[list(h) for h in settings.hidden_candidates]
            )
            applied[f"bnn.{name}.hidden_candidates"] = group.hidden_candidates
        groups[name] = group
    train = bnn.train
    if train.max_epochs == schema.train.max_epochs:
        train = dataclasses.replace(train, max_epochs=settings.max_epochs)
        applied["bnn.train.max_epochs"] = settings.max_epochs
    if n_patterns >= settings.min_patterns:
        if train.val_split == schema.train.val_split:
            train = dataclasses.replace(train, val_split="by_trajectory")
            applied["bnn.train.val_split"] = "by_trajectory"
        if train.refit == schema.train.refit:
            train = dataclasses.replace(train, refit=True)
            applied["bnn.train.refit"] = True
    out = dataclasses.replace(bnn, kinematic=groups["kinematic"], dynamic=groups["dynamic"])
    return dataclasses.replace(out, train=train), OwnDataPlan(settings, applied)
