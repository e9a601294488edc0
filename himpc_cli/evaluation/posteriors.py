"""The posteriors a trained group offers, and prediction and refitting with each of them.

A :class:`~himpc_cli.bnn.TrainedBNN` may carry several approximate posteriors over its
weights (the mean-field one it was trained with, and e.g. a Laplace/GGN one fitted after
training): ``TrainedBNN.posteriors`` names them and ``predict(x, posterior=name)`` uses one.
Groups of older model artifacts only have the mean-field posterior; this module hides the
difference so the evaluation treats every model alike.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from himpc_cli.bnn import Prediction, TrainedBNN

MEANFIELD = "meanfield"
LAPLACE = "laplace"


def posterior_names(bnn: TrainedBNN) -> tuple[str, ...]:
    """Names of the posteriors ``bnn`` can predict with (at least ``meanfield``)."""
    names = getattr(bnn, "posteriors", None)
    return tuple(str(n) for n in names) if names else (MEANFIELD,)


def predict_with(bnn: TrainedBNN, x: np.ndarray, posterior: str) -> Prediction:
    """Predictive (N, E) of ``bnn`` at physical inputs x (N, n_in) under ``posterior``."""
    if posterior not in posterior_names(bnn):
        raise ValueError(f"posterior {posterior!r} not available (have "
                         f"{', '.join(posterior_names(bnn))})")
    if hasattr(bnn, "posteriors"):
        return bnn.predict(x, posterior=posterior)
    return bnn.predict(x)


def refit_posteriors(source: TrainedBNN, retrained: TrainedBNN, x: np.ndarray,
                     y: np.ndarray) -> TrainedBNN:
    """Give ``retrained`` the posteriors ``source`` has beyond mean-field, fitted on the
    rows it was trained on: x physical inputs (N, n_in), y targets minus baseline (N, E).

    Only Laplace is known; its settings are those recorded with ``source``'s Laplace fit
    (``source.laplace_config`` when the model stores one)."""
    if LAPLACE not in posterior_names(source):
        return retrained
    from himpc_cli.bnn.laplace import fit_laplace  # only present once Laplace is available

    cfg: Any = getattr(source, "laplace_config", None)
    return fit_laplace(retrained, x, y, cfg)
