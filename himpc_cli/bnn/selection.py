"""Choosing a group's architecture: every candidate of ``hidden_candidates`` trained with
the same seed, validation part and settings, scored on data it was not fitted to.

Scores: ``val_nll``, the mean Gaussian NLL of the predictive (default posterior,
β⁻¹ + epistemic variance) on the validation part that early stopping also uses, summed over
the group's networks (lower is better; it penalises both misfit and miscalibration); or
``evidence``, the Laplace posterior's log evidence on the training part summed over the
networks (higher is better; no held-out rows needed). Training length is chosen per
network by early stopping on the same validation part.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from .model import TrainedBNN
from .spec import BNNSpec, TrainConfig
from .train import validation_indices


@dataclass
class Candidate:
    """One trained candidate and its score (lower is better)."""

    hidden: tuple[int, ...]
    bnn: TrainedBNN
    score: float
    val_nll: list[float]
    log_evidence: list[float] | None

    def summary(self) -> dict[str, Any]:
        """JSON-able record for the model manifest."""
        return {
            "hidden": list(self.hidden),
            "score": self.score,
            "val_nll": self.val_nll,
            "log_evidence": self.log_evidence,
            "epochs_run": self.bnn.info.get("epochs_run"),
            "best_epoch": [int(v) for v in self.bnn.best_epoch],
        }


def validation_nll(bnn: TrainedBNN, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Mean Gaussian NLL per network of the predictive on (x, y) [nats], shape (E,)."""
    pred = bnn.predict(x)
    resid = y - pred.mean
    return np.mean(0.5 * np.log(2 * math.pi * pred.var) + resid**2 / (2 * pred.var), axis=0)


def select_architecture(
    x: np.ndarray,
    y: np.ndarray,
    spec: BNNSpec,
    candidates: list[tuple[int, ...]],
    train_cfg: TrainConfig,
    seed: int,
    select_by: str,
    train: Callable[[BNNSpec], TrainedBNN],
    laplace: Callable[[TrainedBNN], TrainedBNN],
    groups: np.ndarray | None = None,
) -> tuple[Candidate, list[Candidate]]:
    """Train every candidate (``train(spec)``) and return the best and all, in the given
    order; the best has its Laplace posterior (``laplace(bnn)``, fitted for every
    candidate only when the evidence is the score). ``x``/``y`` are the rows training saw,
    physical units; ``groups`` as for the validation split of training."""
    val = validation_indices(x.shape[0], train_cfg, seed, groups)
    out = []
    for hidden in candidates:
        bnn = train(dataclasses.replace(spec, hidden=tuple(hidden)))
        evidence = None
        if select_by == "evidence":
            bnn = laplace(bnn)
            evidence = [float(v) for v in bnn.info["laplace"]["log_evidence"]]
        nll = validation_nll(bnn, x[val], y[val])
        score = -float(np.sum(evidence)) if evidence is not None else float(np.sum(nll))
        out.append(Candidate(tuple(hidden), bnn, score, [float(v) for v in nll], evidence))
    best = min(out, key=lambda c: c.score)
    if best.bnn.laplace is None:
        best.bnn = laplace(best.bnn)
    return best, out
