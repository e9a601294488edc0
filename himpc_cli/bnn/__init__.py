"""Bayesian neural networks (mean-field Flipout VI, plus a linearised Laplace / GGN posterior
at the VI mean) with exact linearised variance and CasADi export, as in Section II-C of the
paper.

Public API:
    BNNSpec, TrainConfig, TrainingCurves          -- configuration / history (spec.py)
    train_bnn_group(X, Y, spec, train_cfg, seed)  -- ELBO training of E networks (train.py)
    TrainedBNN (.predict, .predict_mc, .to_casadi, .to_state, .from_state)  (model.py)
    fit_laplace(trained, x, y, cfg), LaplacePosterior  -- Laplace / GGN posterior (laplace.py)
    predict_linearised, predict_mc, Prediction    -- predictive distribution (predictive.py)
    export_casadi, CasadiBNN                      -- SX mean/variance functions (casadi_export.py)
    check_finite, check_xy                        -- input validation (validate.py)

The names are imported on first use (module ``__getattr__``): ``import himpc_cli.bnn`` or
``himpc_cli.bnn.stage_config`` (the config schema) does not import torch or CasADi, so the
command line's ``--help``, ``info`` and listings start without them.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from himpc_cli.lazy import lazy_exports

if TYPE_CHECKING:
    from .casadi_export import CasadiBNN, evaluate_casadi, export_casadi
    from .laplace import LaplacePosterior, fit_laplace
    from .model import TrainedBNN
    from .predictive import (
        Prediction,
        predict_linearised,
        predict_linearised_torch,
        predict_mc,
    )
    from .serialize import from_state, to_state
    from .spec import BNNSpec, TrainConfig, TrainingCurves
    from .stage_config import POSTERIORS, LaplaceSettings
    from .train import make_progress, train_bnn_group
    from .validate import check_finite, check_xy

_SOURCES = {
    "casadi_export": ("CasadiBNN", "evaluate_casadi", "export_casadi"),
    "laplace": ("LaplacePosterior", "fit_laplace"),
    "model": ("TrainedBNN",),
    "predictive": ("Prediction", "predict_linearised", "predict_linearised_torch", "predict_mc"),
    "serialize": ("from_state", "to_state"),
    "spec": ("BNNSpec", "TrainConfig", "TrainingCurves"),
    "stage_config": ("POSTERIORS", "LaplaceSettings"),
    "train": ("make_progress", "train_bnn_group"),
    "validate": ("check_finite", "check_xy"),
}

__all__ = [
    "BNNSpec",
    "POSTERIORS",
    "CasadiBNN",
    "LaplacePosterior",
    "LaplaceSettings",
    "Prediction",
    "TrainConfig",
    "TrainedBNN",
    "TrainingCurves",
    "check_finite",
    "check_xy",
    "evaluate_casadi",
    "export_casadi",
    "fit_laplace",
    "from_state",
    "make_progress",
    "predict_linearised",
    "predict_linearised_torch",
    "predict_mc",
    "to_state",
    "train_bnn_group",
]


__getattr__, __dir__ = lazy_exports(__name__, _SOURCES, globals())
