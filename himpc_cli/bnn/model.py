"""``TrainedBNN``: a trained network group as plain float64 numpy arrays.

Shapes (E = n_networks, layer l with fan_in fi and fan_out fo):
``w_mu[l]``/``w_sigma[l]`` (E, fi, fo); ``b_mu[l]``/``b_sigma[l]`` (E, fo);
``x_mean``/``x_std`` (n_inputs,) physical input units; ``y_mean``/``y_std`` (E,) physical output
units; ``noise_var`` (E,) beta^-1 in physical output units^2.
Network e maps x_n = (x - x_mean) / x_std to y_n, and y = y_mean[e] + y_std[e] * y_n.

Posteriors: ``meanfield`` (the VI sigmas above, always present) and ``laplace`` (the
:class:`~.laplace.LaplacePosterior` in ``laplace``, set by :func:`~.laplace.fit_laplace`).
``default_posterior`` is the one ``predict``/``to_casadi`` use when called without one.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np
import torch

from .functional import flatten_numpy
from .spec import BNNSpec, TrainConfig, TrainingCurves

if TYPE_CHECKING:
    from .casadi_export import CasadiBNN
    from .laplace import LaplacePosterior
    from .predictive import Prediction

TorchLayers = list[tuple[torch.Tensor, torch.Tensor]]


@dataclass
class TrainedBNN:
    """A trained group of E Bayesian networks (posterior means and stds of every parameter)."""

    spec: BNNSpec
    train_cfg: TrainConfig
    w_mu: list[np.ndarray]
    w_sigma: list[np.ndarray]
    b_mu: list[np.ndarray]
    b_sigma: list[np.ndarray]
    x_mean: np.ndarray
    x_std: np.ndarray
    y_mean: np.ndarray
    y_std: np.ndarray
    noise_var: np.ndarray
    curves: TrainingCurves
    best_epoch: np.ndarray
    seed: int
    info: dict[str, Any] = field(default_factory=dict)
    laplace: LaplacePosterior | None = None
    default_posterior: str = "meanfield"

    def __post_init__(self) -> None:
        self.resolve_posterior(None)

    # ----------------------------------------------------------------- views
    @property
    def n_networks(self) -> int:
        return self.spec.n_networks

    @property
    def n_inputs(self) -> int:
        return self.spec.n_inputs

    @property
    def noise_var_norm(self) -> np.ndarray:
        """beta^-1 in normalised output units, (E,)."""
        return self.noise_var / self.y_std**2

    def torch_layers(self, dtype: torch.dtype = torch.float64) -> tuple[TorchLayers, TorchLayers]:
        """([(W_mu, b_mu)], [(W_sigma^2, b_sigma^2)]) as tensors, W (E, fi, fo), b (E, 1, fo)."""
        mu: TorchLayers = []
        s2: TorchLayers = []
        for wm, ws, bm, bs in zip(self.w_mu, self.w_sigma, self.b_mu, self.b_sigma, strict=True):
            mu.append(
                (
                    torch.as_tensor(wm, dtype=dtype),
                    torch.as_tensor(bm, dtype=dtype)[:, None, :],
                )
            )
            s2.append(
                (
                    torch.as_tensor(ws**2, dtype=dtype),
                    torch.as_tensor(bs**2, dtype=dtype)[:, None, :],
                )
            )
        return mu, s2

    def flat_params(self, e: int) -> tuple[np.ndarray, np.ndarray]:
        """(w* (P,), diag of A^-1 = sigma^2 (P,)) of network e, in functional.py's order."""
        mu = flatten_numpy([(w[e], b[e]) for w, b in zip(self.w_mu, self.b_mu, strict=True)])
        sg = flatten_numpy([(w[e], b[e]) for w, b in zip(self.w_sigma, self.b_sigma, strict=True)])
        return mu, sg**2

    @property
    def posteriors(self) -> tuple[str, ...]:
        """Posteriors this group holds: ``("meanfield",)`` or ``("meanfield", "laplace")``."""
        return ("meanfield", "laplace") if self.laplace is not None else ("meanfield",)

    def resolve_posterior(self, posterior: str | None) -> str:
        """``posterior`` or the default; ``ValueError`` naming an unknown or missing one."""
        name = self.default_posterior if posterior is None else posterior
        if name not in ("meanfield", "laplace"):
            raise ValueError(f"unknown posterior {name!r} (known: meanfield, laplace)")
        if name not in self.posteriors:
            raise ValueError(
                f"posterior {name!r} is not stored in this model (it has "
                f"{', '.join(self.posteriors)}; retrain with train-bnn)"
            )
        return name

    # ----------------------------------------------------------- prediction
    def predict(self, x: np.ndarray, posterior: str | None = None) -> Prediction:
        """Linearised predictive (paper eq. 3) for x (N, n_inputs), physical units; (N, E).

        ``posterior``: ``meanfield``, ``laplace`` or None (the group's default)."""
        from .predictive import predict_linearised

        return predict_linearised(self, x, self.resolve_posterior(posterior))

    def predict_mc(self, x: np.ndarray, n_samples: int = 1000, seed: int = 0) -> Prediction:
        """Monte-Carlo predictive with ``n_samples`` weight draws from q; (N, E) arrays."""
        from .predictive import predict_mc

        return predict_mc(self, x, n_samples=n_samples, seed=seed)

    def to_casadi(self, posterior: str | None = None, rank: int | None = None) -> CasadiBNN:
        """CasADi SX export (mean and variance functions of the physical input).

        ``posterior`` None: the default. For ``laplace``, ``rank`` None uses the stored rank
        per network (truncated form), r >= n_params the exact form; ignored for meanfield.
        """
        from .casadi_export import export_casadi

        return export_casadi(self, posterior=self.resolve_posterior(posterior), rank=rank)

    # -------------------------------------------------------- serialisation
    def to_state(self) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        """(flat dict of float64 arrays, JSON-able metadata); see :mod:`.serialize`."""
        from .serialize import to_state

        return to_state(self)

    @classmethod
    def from_state(cls, arrays: dict[str, np.ndarray], meta: dict[str, Any]) -> TrainedBNN:
        """Validate and rebuild; ``ValueError`` naming the bad entry on any mismatch."""
        from .serialize import from_state

        return from_state(arrays, meta)
