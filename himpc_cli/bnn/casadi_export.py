"""Exact CasADi export of a trained BNN group (SX graphs of the physical input).

For each network e the MLP is written once (``functional.mlp_forward`` with CasADi ops) as a
function of the normalised input row and an SX weight vector w (P,). The linearised variance
uses g = casadi.jacobian(y, w); then w* (posterior mean) is substituted numerically and the
diagonal posterior covariance enters as constants:

    mean_e(x) = y_mean_e + y_std_e * y_e(x_n, w*),
    var_e(x)  = noise_var_e + y_std_e^2 * sum_p g_p(x_n, w*)^2 sigma_p^2,   x_n = (x - m) / s.

The resulting SX Functions depend on x only, are differentiable w.r.t. x and can be
code-generated (``Function.generate``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import casadi
import numpy as np

from .functional import CASADI_OPS, mlp_forward, unflatten_casadi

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


def network_sx(trained: TrainedBNN, e: int, xn: casadi.SX) -> tuple[casadi.SX, casadi.SX]:
    """(y, epistemic g^T A^-1 g) of network e in normalised units, SX of xn (1, n_in) only."""
    sizes = trained.spec.layer_sizes
    w_star, s2 = trained.flat_params(e)
    w = casadi.SX.sym("w", w_star.size)
    y = mlp_forward(xn, unflatten_casadi(w, sizes), CASADI_OPS)  # (1, 1)
    g = casadi.jacobian(y, w)  # (1, P)
    epi = casadi.mtimes(casadi.power(g, 2), casadi.DM(s2))  # (1, 1)
    w_num = casadi.DM(w_star)
    y_x, epi_x = casadi.substitute([y, epi], [w], [w_num])
    return y_x, epi_x


def export_casadi(trained: TrainedBNN, prefix: str = "bnn") -> CasadiBNN:
    """Build the mean/variance SX Functions (normalisation folded in) for a group."""
    n_in = trained.n_inputs
    x = casadi.SX.sym("x", n_in)
    xn = ((x - casadi.DM(trained.x_mean)) / casadi.DM(trained.x_std)).T  # (1, n_in)
    means, variances = [], []
    for e in range(trained.n_networks):
        y_n, epi_n = network_sx(trained, e, xn)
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
