"""Batched mean-field Flipout dense layers (Wen et al., 2018) for E networks at once.

Hand-written because bayesian-torch needs torchvision, which fails to import beside torch 2.13.

Every parameter carries a leading network dimension E, so E independent networks of the same
architecture run in one ``torch.baddbmm``. Posterior per weight q(w) = N(mu, sigma^2) with
sigma = softplus(rho); prior N(0, alpha^-1); the KL is analytic. Flipout: one perturbation
dW = sigma * eps is drawn per minibatch and decorrelated per example with random signs,

    out = x @ mu_W + mu_b + ((x * s_in) @ dW + db) * s_out,

with db = sigma_b * eps_b also shared per batch and flipped by s_out (Flipout on the bias,
seen as a weight row fed by a constant input). For one example the perturbation is exactly
N(0, sigma^2) whatever the signs are (dW is symmetric); the signs decorrelate examples.
The sign vectors are shared by the E networks (they are independent models, so this changes
no network's estimator) and, in training, drawn for a whole epoch in one call: random-number
generation dominated the step time on this CPU.
"""

from __future__ import annotations

import math

import torch
from torch import nn
from torch.nn import functional as F

from .functional import TORCH_OPS
from .spec import BNNSpec


def inverse_softplus(sigma: torch.Tensor) -> torch.Tensor:
    """rho with softplus(rho) = sigma (numerically stable for small and large sigma)."""
    return sigma + torch.log(-torch.expm1(-sigma))


def random_signs(
    shape: tuple[int, ...], generator: torch.Generator | None, dtype: torch.dtype
) -> torch.Tensor:
    """Independent +-1 entries (probability 1/2 each) of ``shape``."""
    r = torch.rand(shape, generator=generator, dtype=dtype)
    return (r < 0.5).to(dtype).mul_(2.0).sub_(1.0)


class BatchedFlipoutLinear(nn.Module):
    """Dense Flipout layer for E networks: (E, B, fan_in) -> (E, B, fan_out).

    Parameters: ``w_mu``/``w_rho`` (E, fan_in, fan_out), ``b_mu``/``b_rho`` (E, 1, fan_out).
    """

    def __init__(
        self,
        n_networks: int,
        fan_in: int,
        fan_out: int,
        *,
        prior_precision: float = 1.0,
        rho_init: float = -6.0,
        generator: torch.Generator | None = None,
        dtype: torch.dtype = torch.float32,
    ) -> None:
        super().__init__()
        self.n_networks, self.fan_in, self.fan_out = n_networks, fan_in, fan_out
        self.prior_precision = float(prior_precision)
        std = 1.0 / math.sqrt(fan_in)  # LeCun-normal init of the means
        w_mu = torch.randn(n_networks, fan_in, fan_out, generator=generator, dtype=dtype) * std
        self.w_mu = nn.Parameter(w_mu)
        self.w_rho = nn.Parameter(torch.full((n_networks, fan_in, fan_out), rho_init, dtype=dtype))
        self.b_mu = nn.Parameter(torch.zeros(n_networks, 1, fan_out, dtype=dtype))
        self.b_rho = nn.Parameter(torch.full((n_networks, 1, fan_out), rho_init, dtype=dtype))

    def w_sigma(self) -> torch.Tensor:
        """Posterior std of the weights, (E, fan_in, fan_out)."""
        return F.softplus(self.w_rho)

    def b_sigma(self) -> torch.Tensor:
        """Posterior std of the biases, (E, 1, fan_out)."""
        return F.softplus(self.b_rho)

    def forward(
        self,
        x: torch.Tensor,
        *,
        sample: bool = True,
        generator: torch.Generator | None = None,
        signs: torch.Tensor | None = None,
    ) -> torch.Tensor:
        """Pre-activation (E, B, fan_out) for x (E, B, fan_in).

        ``sample=False`` uses the posterior mean weights (deterministic). ``signs`` (B,
        fan_in + fan_out) are the Flipout sign vectors [s_in | s_out] per example (drawn here
        if None); they are shared by the E networks, which is harmless because the networks
        are independent (each one still sees independent signs across its examples).
        """
        mean = torch.baddbmm(self.b_mu, x, self.w_mu)
        if not sample:
            return mean
        return mean + self.perturbation(x, self.w_sigma(), self.b_sigma(), generator, signs)

    def perturbation(
        self,
        x: torch.Tensor,
        w_sigma: torch.Tensor,
        b_sigma: torch.Tensor,
        generator: torch.Generator | None,
        signs: torch.Tensor | None,
    ) -> torch.Tensor:
        """Flipout term ((x * s_in) @ dW + db) * s_out, (E, B, fan_out).

        dW = w_sigma * eps, db = b_sigma * eps' are drawn once per call (per minibatch); the
        bias perturbation is flipped by s_out like a weight row fed by a constant input.
        """
        if signs is None:
            signs = random_signs((x.shape[1], self.fan_in + self.fan_out), generator, x.dtype)
        s_in, s_out = signs[:, : self.fan_in], signs[:, self.fan_in :]
        eps_w = torch.randn(w_sigma.shape, generator=generator, dtype=x.dtype, device=x.device)
        eps_b = torch.randn(b_sigma.shape, generator=generator, dtype=x.dtype, device=x.device)
        return torch.baddbmm(b_sigma * eps_b, x * s_in, w_sigma * eps_w) * s_out

    def kl_from_sigma(self, w_sigma: torch.Tensor, b_sigma: torch.Tensor) -> torch.Tensor:
        """Analytic KL(q || p) of this layer per network, (E,), for given posterior stds."""
        a = self.prior_precision
        total = torch.zeros(self.n_networks, dtype=self.w_mu.dtype, device=self.w_mu.device)
        for mu, sigma in ((self.w_mu, w_sigma), (self.b_mu, b_sigma)):
            # KL(N(mu, s^2) || N(0, 1/a)) = 0.5 * (a (s^2 + mu^2) - 1 - log(a s^2))
            term = 0.5 * (a * (sigma.square() + mu.square()) - 1.0 - math.log(a)) - torch.log(sigma)
            total = total + term.flatten(1).sum(1)
        return total

    def kl(self) -> torch.Tensor:
        """KL(q || p) summed over this layer's weights and biases, per network: (E,)."""
        return self.kl_from_sigma(self.w_sigma(), self.b_sigma())


class BatchedBNN(nn.Module):
    """E independent Flipout MLPs (scalar output each) of one architecture.

    Input x (B, n_in) shared by all networks or (E, B, n_in); output (E, B), normalised units.
    """

    def __init__(
        self,
        spec: BNNSpec,
        *,
        generator: torch.Generator | None = None,
        dtype: torch.dtype = torch.float32,
    ) -> None:
        super().__init__()
        self.spec = spec
        self.layers = nn.ModuleList(
            BatchedFlipoutLinear(
                spec.n_networks,
                fi,
                fo,
                prior_precision=spec.prior_precision,
                rho_init=spec.rho_init,
                generator=generator,
                dtype=dtype,
            )
            for fi, fo in spec.layer_shapes
        )

    @property
    def n_signs(self) -> int:
        """Flipout signs needed per example: sum over layers of fan_in + fan_out."""
        return sum(fi + fo for fi, fo in self.spec.layer_shapes)

    def _expand(self, x: torch.Tensor) -> torch.Tensor:
        return x.unsqueeze(0).expand(self.spec.n_networks, -1, -1) if x.dim() == 2 else x

    def forward(
        self,
        x: torch.Tensor,
        *,
        sample: bool = True,
        generator: torch.Generator | None = None,
    ) -> torch.Tensor:
        """Network outputs (E, B); ``sample`` selects a Flipout sample vs the posterior mean."""
        if sample:
            return self.sample_with_kl(x, generator=generator)[0]
        h = self._expand(x)
        n = len(self.layers)
        for i, layer in enumerate(self.layers):
            z = layer(h, sample=False)
            h = TORCH_OPS.act(z) if i < n - 1 else z
        return h.squeeze(-1)

    def sample_with_kl(
        self,
        x: torch.Tensor,
        *,
        generator: torch.Generator | None = None,
        signs: torch.Tensor | None = None,
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """One Flipout forward pass (E, B) and the KL per network (E,), sharing softplus(rho).

        Args:
            x: (B, n_in) shared input or (E, B, n_in).
            signs: optional (B, n_signs) +-1 table, columns laid out layer by layer as
                [s_in | s_out]; drawn from ``generator`` if None.
        """
        h = self._expand(x)
        if signs is None:
            signs = random_signs((h.shape[1], self.n_signs), generator, h.dtype)
        n = len(self.layers)
        kl = torch.zeros(self.spec.n_networks, dtype=h.dtype, device=h.device)
        k = 0
        for i, layer in enumerate(self.layers):
            ws, bs = layer.w_sigma(), layer.b_sigma()
            width = layer.fan_in + layer.fan_out
            z = torch.baddbmm(layer.b_mu, h, layer.w_mu) + layer.perturbation(
                h, ws, bs, generator, signs[:, k : k + width]
            )
            k += width
            kl = kl + layer.kl_from_sigma(ws, bs)
            h = TORCH_OPS.act(z) if i < n - 1 else z
        return h.squeeze(-1), kl

    def kl(self) -> torch.Tensor:
        """Total KL per network, (E,)."""
        return sum((layer.kl() for layer in self.layers), start=torch.zeros(()))

    def mean_layers(self) -> list[tuple[torch.Tensor, torch.Tensor]]:
        """[(W_mu (E, fi, fo), b_mu (E, 1, fo))], detached."""
        return [(lay.w_mu.detach(), lay.b_mu.detach()) for lay in self.layers]

    def sigma_layers(self) -> list[tuple[torch.Tensor, torch.Tensor]]:
        """[(W_sigma (E, fi, fo), b_sigma (E, 1, fo))], detached."""
        return [(lay.w_sigma().detach(), lay.b_sigma().detach()) for lay in self.layers]
