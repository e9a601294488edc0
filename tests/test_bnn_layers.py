"""Batched Flipout layer: shapes, analytic KL, Flipout marginals, network independence."""

from __future__ import annotations

import math

import torch

from himpc_cli.bnn import BNNSpec
from himpc_cli.bnn.layers import BatchedBNN, BatchedFlipoutLinear, inverse_softplus


def test_shapes_and_mean_path() -> None:
    g = torch.Generator().manual_seed(0)
    lay = BatchedFlipoutLinear(3, 5, 7, generator=g, dtype=torch.float64)
    x = torch.randn(3, 11, 5, dtype=torch.float64)
    assert lay(x, sample=True, generator=g).shape == (3, 11, 7)
    expect = torch.einsum("ebi,eio->ebo", x, lay.w_mu) + lay.b_mu
    torch.testing.assert_close(lay(x, sample=False), expect)
    assert lay.kl().shape == (3,)


def test_inverse_softplus() -> None:
    s = torch.tensor([1e-6, 1e-3, 0.5, 3.0, 30.0], dtype=torch.float64)
    torch.testing.assert_close(torch.nn.functional.softplus(inverse_softplus(s)), s)


def test_kl_matches_closed_form() -> None:
    alpha = 4.0
    lay = BatchedFlipoutLinear(2, 3, 4, prior_precision=alpha, dtype=torch.float64)
    mu = torch.cat([lay.w_mu.flatten(1), lay.b_mu.flatten(1)], 1)
    sig = torch.cat([lay.w_sigma().flatten(1), lay.b_sigma().flatten(1)], 1)
    sp = 1.0 / math.sqrt(alpha)
    ref = (torch.log(sp / sig) + (sig**2 + mu**2) / (2 * sp**2) - 0.5).sum(1)
    torch.testing.assert_close(lay.kl(), ref)
    # against torch.distributions
    q = torch.distributions.Normal(mu, sig)
    p = torch.distributions.Normal(torch.zeros_like(mu), sp * torch.ones_like(mu))
    torch.testing.assert_close(lay.kl(), torch.distributions.kl_divergence(q, p).sum(1))


def test_flipout_marginal_per_example() -> None:
    """Each example's pre-activation ~ N(x mu + b, x^2 sigma_w^2 + sigma_b^2)."""
    g = torch.Generator().manual_seed(1)
    lay = BatchedFlipoutLinear(2, 3, 2, rho_init=-1.0, generator=g, dtype=torch.float64)
    x = torch.randn(2, 4, 3, generator=g, dtype=torch.float64)
    with torch.no_grad():
        draws = torch.stack([lay(x, generator=g) for _ in range(6000)])  # (S, E, B, O)
        mean = lay(x, sample=False)
        var = torch.einsum("ebi,eio->ebo", x**2, lay.w_sigma() ** 2) + lay.b_sigma() ** 2
    s = draws.shape[0]
    assert ((draws.mean(0) - mean).abs() / (var / s).sqrt()).max() < 5.0
    assert ((draws.var(0) / var - 1).abs()).max() < 5.0 * math.sqrt(2.0 / s)


def test_flipout_decorrelates_examples() -> None:
    """Two copies of the same input in one batch get (nearly) uncorrelated perturbations."""
    g = torch.Generator().manual_seed(2)
    lay = BatchedFlipoutLinear(1, 3, 1, rho_init=0.0, generator=g, dtype=torch.float64)
    x = torch.ones(1, 2, 3, dtype=torch.float64)
    with torch.no_grad():
        d = torch.stack([lay(x, generator=g) - lay(x, sample=False) for _ in range(4000)])
    c = torch.corrcoef(d[:, 0, :, 0].T)[0, 1]
    assert abs(float(c)) < 0.1  # shared-perturbation (plain reparam) would give 1.0


def test_networks_are_independent() -> None:
    spec = BNNSpec(4, (6, 5), 3, noise_var=1.0)
    g = torch.Generator().manual_seed(3)
    model = BatchedBNN(spec, generator=g, dtype=torch.float64)
    x = torch.randn(9, 4, dtype=torch.float64)
    out, kl = model.sample_with_kl(x, generator=g)
    assert out.shape == (3, 9) and kl.shape == (3,)
    (out[1].sum() + kl[1]).backward()
    for p in model.parameters():
        assert torch.all(p.grad[0] == 0) and torch.all(p.grad[2] == 0)
        assert torch.any(p.grad[1] != 0)


def test_real_robot_architectures_by_config() -> None:
    kin = BatchedBNN(BNNSpec(4, (20,), 3, noise_var=1e-6))
    dyn = BatchedBNN(BNNSpec(8, (30, 10), 4, noise_var=1e-2))
    assert kin(torch.zeros(2, 4)).shape == (3, 2)
    assert dyn(torch.zeros(2, 8)).shape == (4, 2)
    assert [lay.w_mu.shape for lay in dyn.layers] == [(4, 8, 30), (4, 30, 10), (4, 10, 1)]
