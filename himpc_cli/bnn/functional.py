"""One network definition shared by torch and CasADi (a tiny backend shim).

The network of one scalar output is an MLP in *normalised* coordinates:

    h_0 = x,  z_l = h_{l-1} W_l + b_l,  h_l = swish(z_l)  (hidden layers),  y = z_L

with W_l of shape (fan_in, fan_out) and b_l of shape (1, fan_out) (row-vector convention).
:func:`mlp_forward` only uses ``ops.matmul`` and ``ops.act``, so the same code builds

* a torch graph for a batch x (B, n_in), or for E networks at once with x (E, B, n_in),
  W (E, fan_in, fan_out), b (E, 1, fan_out) (``@`` broadcasts the leading network dimension);
* a CasADi SX graph with x a (1, n_in) row and W, b SX matrices;
* a numpy evaluation, batched like torch (``NUMPY_OPS``).

The flat parameter vector w of one network (used for g = dy/dw) stacks, layer by layer,
W_l in row-major order followed by b_l; :func:`unflatten` is the inverse for both backends.

:func:`mlp_output_and_gradient` returns y together with g = dy/dw in closed form from one
backward sweep (dy/dW_l[i, j] = h_{l-1,i} delta_{l,j}, dy/db_l = delta_l, delta_L = 1,
delta_{l-1} = (delta_l W_l^T) * swish'(z_{l-1})): a few matrix products instead of a
Jacobian of a symbolic weight vector, which keeps the CasADi graphs small.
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

    def matmul_t(self, a: Any, b: Any) -> Any:
        """a @ b^T (b a weight matrix)."""

    def ones_like(self, z: Any) -> Any:
        """Ones of the shape of z."""

    def outer_flat(self, h: Any, d: Any) -> Any:
        """Row-major flattened outer product h_i d_j: torch (..., fi*fo), CasADi (fi*fo, 1)."""

    def bias_part(self, d: Any) -> Any:
        """delta as the bias block of g: torch unchanged (..., fo), CasADi a column (fo, 1)."""

    def concat(self, parts: Sequence[Any]) -> Any:
        """Join the blocks of g: torch along the last axis, CasADi vertically."""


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

    @staticmethod
    def matmul_t(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
        return a @ b.transpose(-1, -2)

    @staticmethod
    def ones_like(z: torch.Tensor) -> torch.Tensor:
        return torch.ones_like(z)

    @staticmethod
    def outer_flat(h: torch.Tensor, d: torch.Tensor) -> torch.Tensor:
        return (h.unsqueeze(-1) * d.unsqueeze(-2)).flatten(-2)

    @staticmethod
    def bias_part(d: torch.Tensor) -> torch.Tensor:
        return d

    @staticmethod
    def concat(parts: Sequence[torch.Tensor]) -> torch.Tensor:
        return torch.cat(list(parts), dim=-1)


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

    @staticmethod
    def matmul_t(a: Any, b: Any) -> Any:
        return casadi.mtimes(a, b.T)

    @staticmethod
    def ones_like(z: Any) -> Any:
        return casadi.DM.ones(z.shape[0], z.shape[1])

    @staticmethod
    def outer_flat(h: Any, d: Any) -> Any:
        # h (1, fi), d (1, fo): (h^T d)^T reshaped column-major = row-major vec of h^T d
        fi, fo = h.shape[1], d.shape[1]
        return casadi.reshape(casadi.mtimes(h.T, d).T, fi * fo, 1)

    @staticmethod
    def bias_part(d: Any) -> Any:
        return d.T

    @staticmethod
    def concat(parts: Sequence[Any]) -> Any:
        return casadi.vertcat(*parts)


class NumpyOps:
    """numpy backend, batched like torch (x (E, B, n_in), W (E, fi, fo), b (E, 1, fo)):
    the numeric evaluation of many points at once along an MPC horizon, where a CasADi
    map's virtual machine costs much more for these small networks."""

    @staticmethod
    def matmul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
        return a @ b

    @staticmethod
    def act(z: np.ndarray) -> np.ndarray:
        return z / (1.0 + np.exp(-z))

    @staticmethod
    def act_grad(z: np.ndarray) -> np.ndarray:
        s = 1.0 / (1.0 + np.exp(-z))
        return s * (1.0 + z * (1.0 - s))

    @staticmethod
    def act_grad2(z: np.ndarray) -> np.ndarray:
        """Second derivative of swish: s (1 − s) (2 + z (1 − 2 s)), s = sigmoid(z)."""
        s = 1.0 / (1.0 + np.exp(-z))
        return s * (1.0 - s) * (2.0 + z * (1.0 - 2.0 * s))

    @staticmethod
    def matmul_t(a: np.ndarray, b: np.ndarray) -> np.ndarray:
        return a @ np.swapaxes(b, -1, -2)

    @staticmethod
    def ones_like(z: np.ndarray) -> np.ndarray:
        return np.ones_like(z)

    @staticmethod
    def outer_flat(h: np.ndarray, d: np.ndarray) -> np.ndarray:
        return (h[..., :, None] * d[..., None, :]).reshape(*h.shape[:-1], -1)

    @staticmethod
    def bias_part(d: np.ndarray) -> np.ndarray:
        return d

    @staticmethod
    def concat(parts: Sequence[np.ndarray]) -> np.ndarray:
        return np.concatenate(list(parts), axis=-1)


TORCH_OPS = TorchOps()
CASADI_OPS = CasadiOps()
NUMPY_OPS = NumpyOps()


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


def forward_sweep(
    x: Any, layers: Sequence[tuple[Any, Any]], ops: Ops
) -> tuple[list[Any], list[Any]]:
    """The forward pass with what a backward sweep needs: (h_0..h_{L−1} layer inputs,
    z_1..z_L pre-activations), shapes as in :func:`mlp_forward`."""
    h, hs, zs = x, [x], []
    n = len(layers)
    for i, (w, b) in enumerate(layers):
        z = ops.matmul(h, w) + b
        zs.append(z)
        if i < n - 1:
            h = ops.act(z)
            hs.append(h)
    return hs, zs


def mlp_output_and_gradient(x: Any, layers: Sequence[tuple[Any, Any]], ops: Ops) -> tuple[Any, Any]:
    """(y, g = dy/dw at the given weights) in closed form, g in the flat order of w.

    Shapes: torch / numpy x (..., B, n_in) -> y (..., B, 1), g (..., B, P); CasADi
    x (1, n_in) -> y (1, 1), g (P, 1).
    """
    y, g, _ = mlp_output_gradients(x, layers, ops)
    return y, g


def mlp_output_gradients(
    x: Any, layers: Sequence[tuple[Any, Any]], ops: Ops
) -> tuple[Any, Any, Any]:
    """(y, g = dy/dw, dy/dx) from one backward sweep; dy/dx (..., B, n_in) (torch, numpy)
    or (1, n_in) (CasADi), in the normalised input units."""
    hs, zs = forward_sweep(x, layers, ops)
    n = len(layers)
    delta = ops.ones_like(zs[-1])
    blocks: list[Any] = []
    for i in range(n - 1, -1, -1):
        blocks = [ops.outer_flat(hs[i], delta), ops.bias_part(delta), *blocks]
        if i > 0:
            delta = ops.matmul_t(delta, layers[i][0]) * ops.act_grad(zs[i - 1])
    return zs[-1], ops.concat(blocks), ops.matmul_t(delta, layers[0][0])


def mlp_input_hessian(x: np.ndarray, layers: Sequence[tuple[np.ndarray, np.ndarray]]) -> np.ndarray:
    """∂²y/∂x² (E, B, n_in, n_in) of the MLP at x (E, B, n_in), numpy (``NUMPY_OPS``
    layout), in the normalised input units: the backward sweep of
    :func:`mlp_output_gradients` differentiated along the n_in input directions (forward
    tangents ż_l of every pre-activation, then δ̇_{l−1} = (δ̇_l W_lᵀ) ⊙ swish′(z_{l−1}) +
    (δ_l W_lᵀ) ⊙ swish″(z_{l−1}) ⊙ ż_{l−1}). Written here because the controllers need it
    batched along a horizon, where a CasADi map of the SX Hessian costs ~4× more."""
    ops = NUMPY_OPS
    hs, zs = forward_sweep(x, layers, ops)
    n_in = x.shape[-1]
    tangent = np.broadcast_to(np.eye(n_in), (*x.shape[:-1], n_in, n_in))  # (E, B, d, n_in)
    z_dots = []
    for i, (w, _) in enumerate(layers[:-1]):
        z_dot = tangent @ w[:, None]  # (E, B, d, fan_out)
        z_dots.append(z_dot)
        tangent = ops.act_grad(zs[i])[..., None, :] * z_dot
    delta = ops.ones_like(zs[-1])  # (E, B, 1)
    delta_dot = np.zeros((*delta.shape[:-1], n_in, 1))
    for i in range(len(layers) - 1, 0, -1):
        w_t = np.swapaxes(layers[i][0], -1, -2)  # (E, fan_out, fan_in)
        back, back_dot = delta @ w_t, delta_dot @ w_t[:, None]
        z = zs[i - 1]
        delta_dot = (
            back_dot * ops.act_grad(z)[..., None, :]
            + (back * ops.act_grad2(z))[..., None, :] * z_dots[i - 1]
        )
        delta = back * ops.act_grad(z)
    return delta_dot @ np.swapaxes(layers[0][0], -1, -2)[:, None]


def layer_shapes(sizes: Sequence[int]) -> list[tuple[int, int]]:
    """[(fan_in, fan_out)] from the layer boundary widths (n_in, *hidden, 1)."""
    return [(int(sizes[i]), int(sizes[i + 1])) for i in range(len(sizes) - 1)]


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
