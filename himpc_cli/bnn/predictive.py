"""Predictive distribution of a trained BNN group, in physical units.

Linearised (paper eq. 3): mean y(x, w*) at the posterior mean w* = mu, variance

    sigma^2(x) = beta^-1 + g(x)^T A^-1 g(x),   g = dy/dw at w*,

with A^-1 = diag(sigma_w^2) for the ``meanfield`` posterior and, for ``laplace``, the full
covariance V diag(1 / (lambda + alpha)) V^T of :mod:`.laplace` (g from the closed-form
backward sweep of ``functional.mlp_output_and_gradient``, projected on the eigenvectors).

For an MLP, dy/dW_l[i, j] = h_{l-1,i} * delta_{l,j} and dy/db_l[j] = delta_{l,j} with
delta_l = dy/dz_l from one backward sweep, so with a diagonal A^-1 the quadratic form is exactly

    g^T A^-1 g = sum_l [ (h_{l-1}^2) @ Sigma2_W_l . delta_l^2 + Sigma2_b_l . delta_l^2 ],

evaluated for a whole batch and all E networks at once (:func:`linearised_moments`). It is
checked against ``torch.func.jacrev`` (:func:`epistemic_variance_jacrev`) in the tests. The
Monte-Carlo predictive (:func:`predict_mc`) samples complete weight sets from q.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, NamedTuple

import numpy as np
import torch

from .functional import (
    TORCH_OPS,
    forward_sweep,
    mlp_forward,
    mlp_output_and_gradient,
    unflatten_torch,
)
from .validate import check_inputs

if TYPE_CHECKING:
    from .laplace import LaplacePosterior
    from .model import TorchLayers, TrainedBNN


class Prediction(NamedTuple):
    """Predictive moments, each (N, E), physical units (variances in units^2)."""

    mean: np.ndarray
    var: np.ndarray
    epistemic_var: np.ndarray


def linearised_moments(
    xn: torch.Tensor, mu: TorchLayers, s2: TorchLayers
) -> tuple[torch.Tensor, torch.Tensor]:
    """Mean y(x, w*) and epistemic g^T A^-1 g, both (E, B), normalised units.

    Args:
        xn: normalised inputs (B, n_in), shared by the E networks.
        mu: [(W_mu (E, fi, fo), b_mu (E, 1, fo))].
        s2: [(W_sigma^2, b_sigma^2)] of the same shapes.
    Differentiable w.r.t. ``xn`` (and the parameters).
    """
    n_net = mu[0][0].shape[0]
    hs, zs = forward_sweep(xn.unsqueeze(0).expand(n_net, -1, -1), mu, TORCH_OPS)
    n = len(mu)
    mean = zs[-1].squeeze(-1)
    delta = torch.ones_like(zs[-1])  # dy/dz_L, (E, B, 1)
    epi = torch.zeros_like(mean)
    for i in range(n - 1, -1, -1):
        sw, sb = s2[i]
        d2 = delta.square()
        epi = epi + (torch.bmm(hs[i].square(), sw) * d2).sum(-1) + (d2 * sb).sum(-1)
        if i > 0:
            delta = torch.bmm(delta, mu[i][0].transpose(1, 2)) * TORCH_OPS.act_grad(zs[i - 1])
    return mean, epi


def mean_and_gradient(xn: torch.Tensor, mu: TorchLayers) -> tuple[torch.Tensor, torch.Tensor]:
    """(y(x, w*) (E, B), g = dy/dw at w* (E, B, P)) in normalised units, xn (B, n_in)."""
    n_net = mu[0][0].shape[0]
    y, g = mlp_output_and_gradient(xn.unsqueeze(0).expand(n_net, -1, -1), mu, TORCH_OPS)
    return y.squeeze(-1), g


def laplace_moments(
    xn: torch.Tensor, mu: TorchLayers, lap: LaplacePosterior, chunk: int = 2048
) -> tuple[torch.Tensor, torch.Tensor]:
    """Mean y(x, w*) and epistemic g^T Sigma g with the Laplace covariance, (E, B) each,
    normalised units; Sigma = V diag(s) V^T, so g^T Sigma g = sum_i (g . v_i)^2 s_i."""
    dt = xn.dtype
    vecs = torch.as_tensor(lap.eigvecs, dtype=dt)  # (E, P, P), columns v_i
    s = torch.as_tensor(lap.cov_eigvals, dtype=dt)  # (E, P)
    means, epis = [], []
    for start in range(0, max(xn.shape[0], 1), chunk):  # bounds the (E, B, P) intermediates
        mean, g = mean_and_gradient(xn[start : start + chunk], mu)
        proj = torch.bmm(g, vecs)  # (E, B, P)
        means.append(mean)
        epis.append((proj.square() * s[:, None, :]).sum(-1))
    return torch.cat(means, -1), torch.cat(epis, -1)


def predict_linearised_torch(
    trained: TrainedBNN, x: torch.Tensor, posterior: str = "meanfield"
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Linearised predictive for physical x (B, n_in): (mean, var, epistemic_var), each (B, E).

    ``posterior``: ``meanfield`` (diagonal A^-1 from VI) or ``laplace`` (needs
    ``trained.laplace``). Computed in ``x.dtype``; differentiable w.r.t. ``x`` (used for the
    CasADi gradient parity).
    """
    dt = x.dtype
    mu, s2 = trained.torch_layers(dt)
    xm = torch.as_tensor(trained.x_mean, dtype=dt)
    xs = torch.as_tensor(trained.x_std, dtype=dt)
    ym = torch.as_tensor(trained.y_mean, dtype=dt)
    ys = torch.as_tensor(trained.y_std, dtype=dt)
    if posterior == "laplace":
        if trained.laplace is None:
            raise ValueError("posterior 'laplace' requested but this model has no Laplace fit")
        mean_n, epi_n = laplace_moments((x - xm) / xs, mu, trained.laplace)
    elif posterior == "meanfield":
        mean_n, epi_n = linearised_moments((x - xm) / xs, mu, s2)
    else:
        raise ValueError(f"unknown posterior {posterior!r} (known: meanfield, laplace)")
    mean = mean_n.T * ys + ym
    epi = epi_n.T * ys.square()
    var = epi + torch.as_tensor(trained.noise_var, dtype=dt)
    return mean, var, epi


def predict_linearised(
    trained: TrainedBNN, x: np.ndarray, posterior: str = "meanfield"
) -> Prediction:
    """Numpy wrapper of :func:`predict_linearised_torch` in float64; x (N, n_in) physical."""
    xa = check_inputs(x, trained.n_inputs, trained.spec.input_names)
    with torch.no_grad():
        mean, var, epi = predict_linearised_torch(
            trained, torch.from_numpy(np.array(xa)), posterior
        )
    return Prediction(mean.numpy(), var.numpy(), epi.numpy())


def epistemic_variance_jacrev(trained: TrainedBNN, x: np.ndarray) -> np.ndarray:
    """Reference g^T A^-1 g (N, E), physical units, with g from ``torch.func.jacrev``.

    Slow-ish (one Jacobian per network); used to verify :func:`linearised_moments`.
    """
    xa = check_inputs(x, trained.n_inputs)
    xn = torch.as_tensor((xa - trained.x_mean) / trained.x_std)
    sizes = trained.spec.layer_sizes
    out = np.empty((xa.shape[0], trained.n_networks))
    for e in range(trained.n_networks):
        w_star, s2 = (torch.as_tensor(a) for a in trained.flat_params(e))

        def f(w: torch.Tensor, xi: torch.Tensor) -> torch.Tensor:
            return mlp_forward(xi[None, :], unflatten_torch(w, sizes), TORCH_OPS)[0, 0]

        g = torch.func.vmap(torch.func.jacrev(f), in_dims=(None, 0))(w_star, xn)  # (N, P)
        out[:, e] = (g.square() @ s2).numpy() * trained.y_std[e] ** 2
    return out


def predict_mc(
    trained: TrainedBNN,
    x: np.ndarray,
    *,
    n_samples: int = 1000,
    seed: int = 0,
    chunk: int = 64,
) -> Prediction:
    """Monte-Carlo predictive: S weight sets w_s ~ q, mean/var of y(x, w_s) plus beta^-1.

    Returns (N, E) arrays in physical units; ``epistemic_var`` is the sample variance over S.
    Uses float64 and a dedicated ``torch.Generator`` seeded with ``seed``.
    """
    xa = check_inputs(x, trained.n_inputs, trained.spec.input_names)
    gen = torch.Generator().manual_seed(int(seed))
    mu, s2 = trained.torch_layers(torch.float64)
    xn = torch.as_tensor((xa - trained.x_mean) / trained.x_std)
    n_net, n_pts = trained.n_networks, xa.shape[0]
    with torch.no_grad():
        shift = mlp_forward(xn.unsqueeze(0).expand(n_net, -1, -1), mu, TORCH_OPS).squeeze(-1)
    # accumulate shifted, normalised samples (avoids cancellation in E[y^2] - E[y]^2)
    s_sum = torch.zeros(n_net, n_pts, dtype=torch.float64)
    s_sq = torch.zeros_like(s_sum)
    done = 0
    with torch.no_grad():
        while done < n_samples:
            s = min(chunk, n_samples - done)
            layers = []
            for (wm, bm), (ws2, bs2) in zip(mu, s2, strict=True):
                w = wm + ws2.sqrt() * torch.randn((s, *wm.shape), generator=gen, dtype=wm.dtype)
                b = bm + bs2.sqrt() * torch.randn((s, *bm.shape), generator=gen, dtype=bm.dtype)
                layers.append((w.flatten(0, 1), b.flatten(0, 1)))  # (S*E, fi, fo)
            h = xn.unsqueeze(0).expand(s * n_net, -1, -1)
            y = mlp_forward(h, layers, TORCH_OPS).squeeze(-1).reshape(s, n_net, n_pts) - shift
            s_sum += y.sum(0)
            s_sq += y.square().sum(0)
            done += s
    ys = torch.as_tensor(trained.y_std)[:, None]
    m_n = s_sum / n_samples
    epi_n = (s_sq / n_samples - m_n.square()).clamp_min(0.0) * n_samples / max(n_samples - 1, 1)
    mean = (m_n + shift) * ys + torch.as_tensor(trained.y_mean)[:, None]
    epi = epi_n * ys.square()
    var = epi + torch.as_tensor(trained.noise_var)[:, None]
    return Prediction(mean.T.numpy(), var.T.numpy(), epi.T.numpy())
