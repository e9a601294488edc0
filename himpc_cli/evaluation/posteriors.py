"""The posteriors a trained group offers, and refitting them on other rows.

A :class:`~himpc_cli.bnn.TrainedBNN` holds the mean-field posterior it was trained with
and, for models trained since the Laplace fit exists, a Laplace/GGN one
(``TrainedBNN.posteriors``); ``predict(x, posterior=name)`` uses one of them.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np
from omegaconf import OmegaConf
from omegaconf.errors import OmegaConfBaseException

from himpc_cli.bnn import Prediction, TrainedBNN, fit_laplace
from himpc_cli.bnn.stage_config import LaplaceSettings
from himpc_cli.errors import UserError

MEANFIELD = "meanfield"
LAPLACE = "laplace"


def posterior_names(bnn: TrainedBNN) -> tuple[str, ...]:
    """Names of the posteriors ``bnn`` can predict with (``meanfield`` first)."""
    return tuple(bnn.posteriors)


def predict_with(bnn: TrainedBNN, x: np.ndarray, posterior: str) -> Prediction:
    """Predictive (N, E) of ``bnn`` at physical inputs x (N, n_in) under ``posterior``."""
    return bnn.predict(x, posterior=posterior)


def laplace_settings(model_manifest: dict[str, Any]) -> LaplaceSettings:
    """The Laplace settings a model was trained with (``config.bnn.laplace`` of its
    manifest; the defaults where it records none)."""
    values = ((model_manifest.get("config") or {}).get("bnn") or {}).get("laplace") or {}
    try:
        return OmegaConf.to_object(OmegaConf.merge(OmegaConf.structured(LaplaceSettings), values))  # type: ignore[return-value]
    except OmegaConfBaseException as exc:
        raise UserError(
            f"model manifest: bnn.laplace does not match the schema: {str(exc).splitlines()[0]}"
        ) from None


def refit_posteriors(
    source: TrainedBNN,
    retrained: TrainedBNN,
    x: np.ndarray,
    y: np.ndarray,
    settings: LaplaceSettings,
) -> TrainedBNN:
    """``retrained`` with the posteriors and default of ``source``: the Laplace posterior,
    if ``source`` has one, is fitted on the rows ``retrained`` was trained on (x physical
    inputs (N, n_in), y targets minus baseline (N, E)) with ``settings``."""
    if LAPLACE in posterior_names(source):
        retrained = fit_laplace(retrained, x, y, settings)
    return dataclasses.replace(retrained, default_posterior=source.default_posterior)
