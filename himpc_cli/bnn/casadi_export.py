"""CasADi export of a trained BNN group (SX graphs of the physical input).

For each network e the MLP is written once (``functional.mlp_output_and_gradient`` with
CasADi ops and the trained mean w* as constants): it gives y(x_n) and, in closed form,
g(x_n) = dy/dw at w* (P, 1). The variance's epistemic part per posterior (normalised units):

* ``meanfield``: g^T diag(sigma_w^2) g (exact);
* ``laplace``, exact (rank >= P): ||F^T g||^2 with Sigma = F F^T, F = V diag(sqrt(s));
* ``laplace``, truncated (rank r < P): alpha^-1 ||g||^2 - ||M_r^T g||^2, the r leading GGN
  directions (``LaplacePosterior.data_factor``): never below the exact value, error
  reported by ``fit_laplace`` (``info['laplace']['truncation']``).

Then, with x_n = (x - m) / s,

    mean_e(x) = y_mean_e + y_std_e * y_e(x_n),
    var_e(x)  = noise_var_e + y_std_e^2 * epistemic_e(x_n).

The resulting SX Functions depend on x only, are differentiable w.r.t. x and can be
code-generated (``Function.generate``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import casadi
import numpy as np

from .functional import CASADI_OPS, mlp_output_and_gradient

if TYPE_CHECKING:
    from .model import TrainedBNN


@dataclass(frozen=True)
class CasadiBNN:
    """CasADi functions of a group; x is (n_inputs, 1), outputs (n_networks, 1).

    ``mean``: x -> mean; ``var``: x -> variance; ``mean_var``: x -> (mean, var). Physical units.
    """

    mean: casadi.Function
    var: casadi.Function
    mean_var: casadi.Function


def _layers_dm(trained: TrainedBNN, e: int) -> list[tuple[casadi.DM, casadi.DM]]:
    return [(casadi.DM(w[e]), casadi.DM(b[e][None, :]))
            for w, b in zip(trained.w_mu, trained.b_mu, strict=True)]


def _sumsq_proj(factor: np.ndarray, g: casadi.SX) -> casadi.SX:
    """||factor^T g||^2 for a constant (P, k) factor."""
    if factor.shape[1] == 0:
        return casadi.SX(0)
    return casadi.sumsqr(casadi.mtimes(casadi.DM(factor.T), g))


def network_sx(
    trained: TrainedBNN, e: int, xn: casadi.SX, posterior: str = "meanfield",
    rank: int | None = None,
) -> tuple[casadi.SX, casadi.SX]:
    """(y, epistemic g^T A^-1 g) of network e in normalised units, SX of xn (1, n_in) only.

    ``rank`` (laplace only): None = the stored rank of network e; >= P = exact form.
    """
    y, g = mlp_output_and_gradient(xn, _layers_dm(trained, e), CASADI_OPS)  # (1,1), (P,1)
    if posterior == "meanfield":
        _, s2 = trained.flat_params(e)
        return y, casadi.mtimes(casadi.DM(s2).T, casadi.power(g, 2))
    lap = trained.laplace
    if posterior != "laplace" or lap is None:
        raise ValueError(f"posterior {posterior!r} cannot be exported (available: "
                         f"{', '.join(trained.posteriors)})")
    n_par = lap.n_params
    r = int(lap.rank[e]) if rank is None else int(rank)
    if r < 0:
        raise ValueError(f"rank must be >= 0, got {r}")
    if r >= n_par:
        return y, _sumsq_proj(lap.cov_factor(e), g)
    alpha = float(lap.alpha[e])
    return y, casadi.sumsqr(g) / alpha - _sumsq_proj(lap.data_factor(e, r), g)


def export_casadi(
    trained: TrainedBNN, prefix: str = "bnn", posterior: str = "meanfield",
    rank: int | None = None,
) -> CasadiBNN:
    """Build the mean/variance SX Functions (normalisation folded in) for a group."""
    n_in = trained.n_inputs
    x = casadi.SX.sym("x", n_in)
    xn = ((x - casadi.DM(trained.x_mean)) / casadi.DM(trained.x_std)).T  # (1, n_in)
    means, variances = [], []
    for e in range(trained.n_networks):
        y_n, epi_n = network_sx(trained, e, xn, posterior, rank)
        ys = float(trained.y_std[e])
        means.append(float(trained.y_mean[e]) + ys * y_n)
        variances.append(float(trained.noise_var[e]) + ys**2 * epi_n)
    mean = casadi.vertcat(*means)
    var = casadi.vertcat(*variances)
    opts = {"cse": True}
    return CasadiBNN(
        mean=casadi.Function(f"{prefix}_mean", [x], [mean], ["x"], ["mean"], opts),
        var=casadi.Function(f"{prefix}_var", [x], [var], ["x"], ["var"], opts),
        mean_var=casadi.Function(
            f"{prefix}_mean_var", [x], [mean, var], ["x"], ["mean", "var"], opts
        ),
    )


def evaluate_casadi(fn: casadi.Function, x: np.ndarray) -> np.ndarray:
    """Evaluate a single-output x -> (E, 1) Function on many rows: x (N, n_in) -> (N, E)."""
    xa = np.asarray(x, dtype=np.float64)
    fm = fn.map(xa.shape[0])
    return np.asarray(fm(xa.T)).T
