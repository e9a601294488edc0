"""One network definition shared by torch and CasADi (a tiny backend shim).

The network of one scalar output is an MLP in *normalised* coordinates:

    h_0 = x,  z_l = h_{l-1} W_l + b_l,  h_l = swish(z_l)  (hidden layers),  y = z_L

with W_l of shape (fan_in, fan_out) and b_l of shape (1, fan_out) (row-vector convention).
:func:`mlp_forward` only uses ``ops.matmul`` and ``ops.act``, so the same code builds

* a torch graph for a batch x (B, n_in), or for E networks at once with x (E, B, n_in),
  W (E, fan_in, fan_out), b (E, 1, fan_out) (``@`` broadcasts the leading network dimension);
* a CasADi SX graph with x a (1, n_in) row and W, b SX matrices.

The flat parameter vector w of one network (used for g = dy/dw) stacks, layer by layer,
W_l in row-major order followed by b_l; :func:`unflatten` is the inverse for both backends.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, Protocol

import casadi
import numpy as np
import torch

Layers = list[tuple[Any, Any]]


class Ops(Protocol):
    """Backend primitives used by the shared network definition."""

    def matmul(self, a: Any, b: Any) -> Any:
        """Matrix product a @ b."""

    def act(self, z: Any) -> Any:
        """Hidden activation (swish)."""

    def act_grad(self, z: Any) -> Any:
        """Derivative of the activation, elementwise."""


class TorchOps:
    """torch backend: swish(z) = z * sigmoid(z)."""

    @staticmethod
    def matmul(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
        return a @ b

    @staticmethod
    def act(z: torch.Tensor) -> torch.Tensor:
        return z * torch.sigmoid(z)

    @staticmethod
    def act_grad(z: torch.Tensor) -> torch.Tensor:
        s = torch.sigmoid(z)
        return s * (1.0 + z * (1.0 - s))


class CasadiOps:
    """CasADi backend (SX or MX): swish(z) = z / (1 + exp(-z))."""

    @staticmethod
    def matmul(a: Any, b: Any) -> Any:
        return casadi.mtimes(a, b)

    @staticmethod
    def act(z: Any) -> Any:
        return z / (1.0 + casadi.exp(-z))

    @staticmethod
    def act_grad(z: Any) -> Any:
        s = 1.0 / (1.0 + casadi.exp(-z))
        return s * (1.0 + z * (1.0 - s))


TORCH_OPS = TorchOps()
CASADI_OPS = CasadiOps()


def mlp_forward(x: Any, layers: Sequence[tuple[Any, Any]], ops: Ops) -> Any:
    """Output z_L of the MLP, shape (..., B, 1) (torch) or (1, 1) (CasADi row input).

    Args:
        x: normalised input, (B, n_in) / (E, B, n_in) torch, or (1, n_in) CasADi.
        layers: [(W_l, b_l)], W_l (…, fan_in, fan_out), b_l (…, 1, fan_out).
        ops: backend primitives.
    """
    h = x
    n = len(layers)
    for i, (w, b) in enumerate(layers):
        z = ops.matmul(h, w) + b
        h = ops.act(z) if i < n - 1 else z
    return h


def layer_shapes(sizes: Sequence[int]) -> list[tuple[int, int]]:
    """[(fan_in, fan_out)] from the layer boundary widths (n_in, *hidden, 1)."""
    return [(int(sizes[i]), int(sizes[i + 1])) for i in range(len(sizes) - 1)]


def unflatten_casadi(w: Any, sizes: Sequence[int]) -> Layers:
    """Split a CasADi column vector w (P, 1) into [(W (fan_in, fan_out), b (1, fan_out))].

    W is read row-major (``W[i, j] = w[k + i * fan_out + j]``), matching numpy's C order.
    """
    out: Layers = []
    k = 0
    for fi, fo in layer_shapes(sizes):
        wl = casadi.reshape(w[k : k + fi * fo], fo, fi).T
        k += fi * fo
        bl = casadi.reshape(w[k : k + fo], 1, fo)
        k += fo
        out.append((wl, bl))
    if k != w.shape[0]:
        raise ValueError(f"flat weight vector has {w.shape[0]} entries, architecture needs {k}")
    return out


def unflatten_torch(w: torch.Tensor, sizes: Sequence[int]) -> Layers:
    """Split a torch vector w (P,) into [(W (fan_in, fan_out), b (1, fan_out))] (row-major)."""
    out: Layers = []
    k = 0
    for fi, fo in layer_shapes(sizes):
        wl = w[k : k + fi * fo].reshape(fi, fo)
        k += fi * fo
        bl = w[k : k + fo].reshape(1, fo)
        k += fo
        out.append((wl, bl))
    if k != w.shape[0]:
        raise ValueError(f"flat weight vector has {w.shape[0]} entries, architecture needs {k}")
    return out


def flatten_numpy(layers: Sequence[tuple[np.ndarray, np.ndarray]]) -> np.ndarray:
    """Flat vector (P,) of one network from [(W (fan_in, fan_out), b (fan_out,))]."""
    parts: list[np.ndarray] = []
    for w, b in layers:
        parts.append(np.asarray(w, dtype=np.float64).reshape(-1))
        parts.append(np.asarray(b, dtype=np.float64).reshape(-1))
    return np.concatenate(parts)
