"""Linearised Laplace / GGN posterior of every network of a trained group (MacKay's evidence).

For network e with trained mean w* (the mean-field VI mean, P parameters), in normalised
units (inputs standardised, outputs y_n = (y - y_mean) / y_std):

    A = beta J^T J + alpha I,   J[n] = dy/dw (x_n, w*) per training row (N, P),
    beta = 1 / noise_var_norm  (the known noise precision, kept fixed),

the generalised Gauss-Newton precision, exact for a linear-in-w model. With the eigenpairs
(lambda_i, v_i) of beta J^T J, alpha maximises the evidence by MacKay's fixed point

    gamma = sum_i lambda_i / (lambda_i + alpha),   alpha <- gamma / ||w*||^2

(gamma: effective number of well-determined parameters), and the log evidence is

    log Z = -beta/2 sum_n r_n^2 - alpha/2 ||w*||^2 + P/2 log alpha + N/2 log beta
            - 1/2 sum_i log(lambda_i + alpha) - N/2 log(2 pi),   r_n = y_n - y(x_n, w*).

The covariance is Sigma = A^-1 = V diag(s) V^T with s_i = 1 / (lambda_i + alpha); the
predictive stays sigma^2 = beta^-1 + g^T Sigma g (paper eq. 3).

Truncated form (for the MPC's CasADi graph): keeping the r leading GGN directions,

    Sigma_r = alpha^-1 I - U_r diag(lambda_i / (alpha (lambda_i + alpha))) U_r^T  >=  Sigma,

i.e. s_i is replaced by the prior variance 1/alpha for i > r. Directions the data barely
constrains (lambda_i << alpha) are then still exact to first order, so the variance stays
right far from the data, and the error g^T (Sigma_r - Sigma) g >= 0 is an upper-bound
(conservative) error. Truncating the covariance's own leading eigen-directions instead
(Sigma ~ U S U^T) would drop exactly the well-determined directions that carry the
variance at the training inputs, each adding about 1/beta there. The report gives the
relative error of the epistemic variance at training inputs and off-data inputs.

Library: laplace-torch 0.5.1 and curvlinops 3.0.1 (PyPI) would replace the venv's torch
2.13 CPU by torch 2.14.1 + CUDA (through backpack/torchvision) and expect an nn.Module,
not the shared functional MLP, so the GGN is built here from the closed-form MLP Jacobian
of ``functional.py`` (checked against ``torch.func.jacrev`` in the tests).
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np
import torch

from .predictive import mean_and_gradient
from .stage_config import LaplaceSettings
from .validate import check_xy

if TYPE_CHECKING:
    from .model import TrainedBNN

REPORT_RANKS = (1, 2, 5, 10, 15, 20, 30, 40, 60, 80, 100, 120, 160, 200, 300, 400)
"""Ranks at which the truncation error curve is reported (those below P, plus P)."""
CHECK_ROWS = 2000
"""Training rows (evenly spaced) at which the truncation error is measured."""
OFFSETS = (1.0, 3.0)
"""Off-data check points: training rows + k * x_std * N(0, I) for each k."""


@dataclass
class LaplacePosterior:
    """Laplace posteriors of the E networks of a group, normalised units.

    ``alpha``, ``gamma``, ``log_evidence`` (E,) float; ``iterations``, ``rank`` (E,) int;
    ``ggn_eigvals`` (E, P) eigenvalues lambda_i of beta J^T J, descending, >= 0;
    ``eigvecs`` (E, P, P) the matching orthonormal eigenvectors as columns; ``n_data`` the
    number of rows fitted; ``report`` JSON-able truncation errors.
    """

    alpha: np.ndarray
    gamma: np.ndarray
    log_evidence: np.ndarray
    iterations: np.ndarray
    rank: np.ndarray
    ggn_eigvals: np.ndarray
    eigvecs: np.ndarray
    n_data: int
    report: dict[str, Any] = field(default_factory=dict)

    @property
    def n_networks(self) -> int:
        return int(self.alpha.shape[0])

    @property
    def n_params(self) -> int:
        return int(self.ggn_eigvals.shape[1])

    @property
    def cov_eigvals(self) -> np.ndarray:
        """s_i = 1 / (lambda_i + alpha), (E, P): eigenvalues of Sigma, ascending."""
        return 1.0 / (self.ggn_eigvals + self.alpha[:, None])

    def covariance(self, e: int) -> np.ndarray:
        """Sigma = A^-1 (P, P) of network e."""
        v = self.eigvecs[e]
        return (v * self.cov_eigvals[e]) @ v.T

    def cov_factor(self, e: int) -> np.ndarray:
        """F (P, P) with Sigma = F F^T exactly (F = V diag(sqrt(s)))."""
        return self.eigvecs[e] * np.sqrt(self.cov_eigvals[e])

    def data_factor(self, e: int, r: int) -> np.ndarray:
        """M (P, r) with Sigma_r = I / alpha - M M^T (the r leading GGN directions)."""
        lam = self.ggn_eigvals[e, :r]
        a = float(self.alpha[e])
        return self.eigvecs[e, :, :r] * np.sqrt(lam / (a * (lam + a)))

    def summary(self) -> dict[str, Any]:
        """Per-network alpha, gamma, log evidence, iterations, rank (JSON-able)."""
        return {
            "alpha": [float(v) for v in self.alpha],
            "gamma": [float(v) for v in self.gamma],
            "log_evidence": [float(v) for v in self.log_evidence],
            "iterations": [int(v) for v in self.iterations],
            "rank": [int(v) for v in self.rank],
            "n_params": self.n_params,
            "n_data": int(self.n_data),
        }


def _check_settings(cfg: LaplaceSettings) -> None:
    if not (cfg.prior_precision_init > 0 and math.isfinite(cfg.prior_precision_init)):
        raise ValueError(
            f"laplace.prior_precision_init must be > 0, got {cfg.prior_precision_init!r}"
        )
    if int(cfg.max_iterations) < 1:
        raise ValueError(f"laplace.max_iterations must be >= 1, got {cfg.max_iterations!r}")
    if not cfg.tolerance > 0:
        raise ValueError(f"laplace.tolerance must be > 0, got {cfg.tolerance!r}")
    if not 0 <= cfg.eig_rtol < 1:
        raise ValueError(f"laplace.eig_rtol must be in [0, 1), got {cfg.eig_rtol!r}")
    if cfg.rank is not None and int(cfg.rank) < 0:
        raise ValueError(f"laplace.rank must be >= 0 or null, got {cfg.rank!r}")
    if not cfg.rank_tolerance > 0:
        raise ValueError(f"laplace.rank_tolerance must be > 0, got {cfg.rank_tolerance!r}")


def gauss_newton(
    xn: torch.Tensor, yn: torch.Tensor, mu: list, chunk: int = 2048
) -> tuple[torch.Tensor, torch.Tensor]:
    """(J^T J (E, P, P), sum of squared residuals (E,)) at w*, normalised units.

    Args:
        xn: normalised inputs (N, n_in), float64.
        yn: normalised targets (E, N).
        mu: trained mean layers [(W (E, fi, fo), b (E, 1, fo))].
    """
    n_net = yn.shape[0]
    n_par = sum(w.shape[1] * w.shape[2] + w.shape[2] for w, _ in mu)
    jtj = torch.zeros(n_net, n_par, n_par, dtype=torch.float64)
    sse = torch.zeros(n_net, dtype=torch.float64)
    with torch.no_grad():
        for start in range(0, xn.shape[0], chunk):
            mean, g = mean_and_gradient(xn[start : start + chunk], mu)  # (E, B), (E, B, P)
            jtj += torch.bmm(g.transpose(1, 2), g)
            sse += (yn[:, start : start + chunk] - mean).square().sum(-1)
    return jtj, sse


def evidence_fixed_point(
    lam: np.ndarray, w2: float, cfg: LaplaceSettings, what: str
) -> tuple[float, float, int]:
    """MacKay's alpha <- gamma / ||w*||^2 to convergence; returns (alpha, gamma, iterations).

    ``lam``: eigenvalues of beta J^T J (P,), >= 0. ValueError if it does not converge.
    """
    alpha = float(cfg.prior_precision_init)
    for it in range(1, int(cfg.max_iterations) + 1):
        gamma = float(np.sum(lam / (lam + alpha)))
        new = gamma / w2
        if not (math.isfinite(new) and new > 0):
            raise ValueError(
                f"{what}: evidence fixed point gave alpha = {new!r} "
                f"(gamma = {gamma:.3g}, ||w*||^2 = {w2:.3g})"
            )
        if abs(new - alpha) <= cfg.tolerance * alpha:
            return new, float(np.sum(lam / (lam + new))), it
        alpha = new
    raise ValueError(
        f"{what}: evidence fixed point did not converge in {cfg.max_iterations} "
        f"iterations (alpha = {alpha:.4g}); raise laplace.max_iterations"
    )


def truncation_curves(proj: np.ndarray, lam: np.ndarray, alpha: float) -> np.ndarray:
    """Relative error of the rank-r truncated epistemic variance, (B, P + 1) for r = 0..P.

    ``proj`` (B, P): g . v_i at B inputs in the GGN eigenbasis (descending lambda). The
    truncated form replaces s_i by 1/alpha for i >= r, adding c_i = proj_i^2 (1/alpha - s_i).
    """
    s = 1.0 / (lam + alpha)
    exact = (proj**2 * s).sum(-1)
    c = proj**2 * (1.0 / alpha - s)
    tail = np.concatenate(
        [np.cumsum(c[:, ::-1], axis=1)[:, ::-1], np.zeros((c.shape[0], 1))], axis=1
    )
    return tail / exact[:, None]


def _check_points(xa: np.ndarray, x_std: np.ndarray) -> dict[str, np.ndarray]:
    """Training rows (at most CHECK_ROWS) and their random offsets by k data stds."""
    idx = np.unique(np.linspace(0, xa.shape[0] - 1, min(CHECK_ROWS, xa.shape[0])).astype(int))
    base = xa[idx]
    rng = np.random.default_rng(0)
    points = {"train": base}
    for k in OFFSETS:
        points[f"offset_{k:g}std"] = base + k * x_std * rng.standard_normal(base.shape)
    return points


def _projections(trained: TrainedBNN, x: np.ndarray, vecs: np.ndarray) -> np.ndarray:
    """g . v_i at physical inputs x (B, n_in): (E, B, P)."""
    mu, _ = trained.torch_layers(torch.float64)
    xn = torch.as_tensor((x - trained.x_mean) / trained.x_std)
    with torch.no_grad():
        _, g = mean_and_gradient(xn, mu)
        return torch.bmm(g, torch.as_tensor(vecs)).numpy()


def _pick_rank(cfg: LaplaceSettings, worst: np.ndarray, n_par: int) -> int:
    """Configured rank (capped at P) or the smallest r whose worst error <= tolerance."""
    if cfg.rank is not None:
        return min(int(cfg.rank), n_par)
    ok = np.flatnonzero(worst <= cfg.rank_tolerance)
    return int(ok[0]) if ok.size else n_par


def fit_laplace(
    trained: TrainedBNN, x: np.ndarray, y: np.ndarray, cfg: LaplaceSettings | None = None
) -> TrainedBNN:
    """Fit the Laplace posterior of every network of ``trained`` at its VI mean.

    Args:
        trained: the trained group (its means, normalisation and beta^-1 are used).
        x: physical inputs of the training rows (N, n_in).
        y: their targets (N, E) as used in training (baseline already subtracted).
        cfg: fixed-point and truncation settings (default ``LaplaceSettings()``).

    Returns:
        A copy of ``trained`` with ``.laplace`` set and ``info['laplace']`` (alpha, gamma,
        log evidence, iterations, rank, truncation errors, fit seconds).

    Raises:
        ValueError: one line: bad inputs or settings, non-finite curvature, a negative GGN
            eigenvalue (not positive semi-definite), or a fixed point that does not converge.
    """
    cfg = cfg or LaplaceSettings()
    _check_settings(cfg)
    xa, ya = check_xy(x, y, trained.spec)
    t0 = time.perf_counter()
    names = list(trained.spec.output_names or [f"y{e}" for e in range(trained.n_networks)])
    xn = torch.as_tensor((xa - trained.x_mean) / trained.x_std)
    yn = torch.as_tensor(((ya - trained.y_mean) / trained.y_std).T.copy())
    mu, _ = trained.torch_layers(torch.float64)
    jtj, sse = gauss_newton(xn, yn, mu)
    n_data, n_par = xa.shape[0], trained.spec.n_params
    beta = 1.0 / trained.noise_var_norm
    n_net = trained.n_networks
    out = {k: np.empty(n_net) for k in ("alpha", "gamma", "log_evidence")}
    iters = np.empty(n_net, dtype=np.int64)
    eigvals = np.empty((n_net, n_par))
    eigvecs = np.empty((n_net, n_par, n_par))
    for e in range(n_net):
        what = f"laplace fit of network {names[e]!r}"
        h = beta[e] * jtj[e].numpy()
        if not np.isfinite(h).all() or not math.isfinite(float(sse[e])):
            raise ValueError(f"{what}: the Gauss-Newton curvature is not finite")
        lam, vec = np.linalg.eigh(0.5 * (h + h.T))
        lam, vec = lam[::-1].copy(), vec[:, ::-1].copy()
        floor = cfg.eig_rtol * max(float(lam[0]), 0.0)
        if lam[-1] < -floor:
            raise ValueError(
                f"{what}: beta J^T J is not positive semi-definite (eigenvalue "
                f"{lam[-1]:.3g}, largest {lam[0]:.3g})"
            )
        lam = np.where(lam <= floor, 0.0, lam)
        w_star, _ = trained.flat_params(e)
        w2 = float(w_star @ w_star)
        if not w2 > 0:
            raise ValueError(f"{what}: the trained mean is all zeros")
        alpha, gamma, it = evidence_fixed_point(lam, w2, cfg, what)
        log_z = (
            -0.5 * beta[e] * float(sse[e])
            - 0.5 * alpha * w2
            + 0.5 * n_par * math.log(alpha)
            + 0.5 * n_data * math.log(beta[e])
            - 0.5 * float(np.sum(np.log(lam + alpha)))
            - 0.5 * n_data * math.log(2.0 * math.pi)
        )
        if not math.isfinite(log_z):
            raise ValueError(f"{what}: log evidence is not finite")
        out["alpha"][e], out["gamma"][e], out["log_evidence"][e] = alpha, gamma, log_z
        iters[e] = it
        eigvals[e], eigvecs[e] = lam, vec

    # truncation error of the rank-r form at training and off-data inputs
    points = _check_points(xa, trained.x_std)
    curves = {
        name: np.stack(
            [
                truncation_curves(p, eigvals[e], out["alpha"][e])
                for e, p in enumerate(_projections(trained, pts, eigvecs))
            ]
        )
        for name, pts in points.items()
    }  # name -> (E, B, P + 1)
    worst = np.max(np.stack([c.max(axis=1) for c in curves.values()]), axis=0)  # (E, P + 1)
    ranks = np.array([_pick_rank(cfg, worst[e], n_par) for e in range(n_net)], dtype=np.int64)
    grid = [r for r in REPORT_RANKS if r < n_par] + [n_par]
    report = {
        "form": "alpha^-1 I - U_r D_r U_r^T (upper bound)",
        "max_rel_err_epistemic": {
            name: [float(c[e, :, ranks[e]].max()) for e in range(n_net)]
            for name, c in curves.items()
        },
        "max_rel_err_vs_rank": {str(r): [float(worst[e, r]) for e in range(n_net)] for r in grid},
        "check_points": {name: int(p.shape[0]) for name, p in points.items()},
    }
    post = LaplacePosterior(
        alpha=out["alpha"],
        gamma=out["gamma"],
        log_evidence=out["log_evidence"],
        iterations=iters,
        rank=ranks,
        ggn_eigvals=eigvals,
        eigvecs=eigvecs,
        n_data=int(n_data),
        report=report,
    )
    info = dict(trained.info)
    info["laplace"] = {
        **post.summary(),
        "truncation": report,
        "fit_seconds": float(time.perf_counter() - t0),
    }
    return dataclasses.replace(trained, laplace=post, info=info)
