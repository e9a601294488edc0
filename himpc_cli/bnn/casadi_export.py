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

Graph form: ``meanfield`` and every ``mean`` are SX Functions (a few hundred nodes per
network). The ``laplace`` ``var``/``mean_var`` are MX Functions: an SX Function x -> (y, g)
per network followed by one dense MX product with the constant factor, so evaluating them
(and their x-derivatives, by MX's matrix-level AD) costs O(rP) flops instead of an SX graph
of ~(2 + 4 n_in) r P nodes. Called with SX arguments (an SX problem) they expand to SX,
where the dense product costs 2 r P nodes per network: that is what the rank keeps small.
All Functions depend on x only, are differentiable w.r.t. x and can be code-generated
(``Function.generate``).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING

import casadi
import numpy as np

from .functional import (
    CASADI_OPS,
    NUMPY_OPS,
    mlp_input_hessian,
    mlp_output_and_gradient,
    mlp_output_gradients,
)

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
    var_hessian_gn: casadi.Function | None = None
    """x -> [H_1 … H_E] (n_in, E·n_in): per network the Gauss-Newton part of ∇²ₓ var_e,
    2 s_e² Jᵀ Σ_e J with J = ∂g_e/∂x (the variance is the quadratic form gᵀΣg of the
    weight gradient g(x), so this is its Hessian without the Σ_p (Σg)_p ∇²g_p term):
    positive semidefinite, numeric (an MX Function, not for inlining). None: not built."""
    input_mean: np.ndarray | None = None
    """Mean of the training inputs (n_in,), physical units; None: unknown."""
    input_std: np.ndarray | None = None
    """Standard deviation of the training inputs (n_in,), physical units; None: unknown."""
    var_batch: Callable[[np.ndarray], np.ndarray] | None = None
    """X (n_in, S) -> var (n_networks, S), numeric: ``var`` at S points at once (a
    ``BatchedVariance``), for evaluation along a horizon; None: not built."""


def _layers_dm(trained: TrainedBNN, e: int) -> list[tuple[casadi.DM, casadi.DM]]:
    return [
        (casadi.DM(w[e]), casadi.DM(b[e][None, :]))
        for w, b in zip(trained.w_mu, trained.b_mu, strict=True)
    ]


def _normalised(trained: TrainedBNN, x: casadi.SX | casadi.MX) -> casadi.SX | casadi.MX:
    return ((x - casadi.DM(trained.x_mean)) / casadi.DM(trained.x_std)).T  # (1, n_in)


def network_sx(trained: TrainedBNN, e: int, xn: casadi.SX) -> tuple[casadi.SX, casadi.SX]:
    """(y, mean-field epistemic g^T diag(sigma^2) g) of network e, normalised units, SX of
    xn (1, n_in) only."""
    y, g = mlp_output_and_gradient(xn, _layers_dm(trained, e), CASADI_OPS)  # (1,1), (P,1)
    return y, covariance_form(trained, e, "meanfield", None)(g, g)


def covariance_form(
    trained: TrainedBNN, e: int, posterior: str, rank: int | None, numeric: bool = False
):
    """q(A, B) = Aᵀ Σ_e B for (P, k) matrices A, B (SX or MX; numpy arrays with
    ``numeric``): network e's weight covariance, mean-field diag(σ_w²), Laplace exact
    F Fᵀ or its truncated rank-r upper bound α⁻¹I − M_r M_rᵀ (normalised units). The
    epistemic variance is q(g, g)."""
    mm, const = (np.matmul, np.asarray) if numeric else (casadi.mtimes, casadi.DM)
    if posterior == "meanfield":
        s2 = trained.flat_params(e)[1]
        if numeric:
            s2c = np.asarray(s2, float)[:, None]
            return lambda a, b: (a * s2c).T @ b
        s2 = casadi.DM(s2)
        return lambda a, b: (
            casadi.mtimes((a * s2).T, b) if a.size2() > 1 else casadi.mtimes(s2.T, a * b)
        )
    lap = trained.laplace
    if lap is None:
        raise ValueError("posterior 'laplace' cannot be exported: this model has no Laplace fit")
    r = int(lap.rank[e]) if rank is None else int(rank)
    if r < 0:
        raise ValueError(f"rank must be >= 0, got {r}")

    def factor_form(fac: np.ndarray | casadi.DM) -> Callable:
        """(A, B) -> (facᵀA)ᵀ(facᵀB), the product facᵀA formed once when B is A."""
        fac_t = fac.T

        def q(a, b):
            fa = mm(fac_t, a)
            return mm(fa.T, fa if b is a else mm(fac_t, b))

        return q

    if r >= lap.n_params:
        return factor_form(const(lap.cov_factor(e)))
    m = lap.data_factor(e, r)
    inv_alpha = 1.0 / float(lap.alpha[e])
    if m.shape[1] == 0:
        return lambda a, b: inv_alpha * mm(a.T, b)
    data = factor_form(const(m))
    return lambda a, b: inv_alpha * mm(a.T, b) - data(a, b)


def feature_function(trained: TrainedBNN, e: int) -> casadi.Function:
    """SX Function xn (1, n_in) -> (y (1, 1), g (P, 1)) of network e at w*, normalised."""
    xn = casadi.SX.sym("xn", 1, trained.n_inputs)
    y, g = mlp_output_and_gradient(xn, _layers_dm(trained, e), CASADI_OPS)
    return casadi.Function(f"net{e}_features", [xn], [y, g], {"cse": True})


def laplace_epistemic(trained: TrainedBNN, e: int, g: casadi.MX, rank: int | None) -> casadi.MX:
    """g^T Sigma g (exact, rank >= P) or its rank-r upper bound, network e, normalised."""
    return covariance_form(trained, e, "laplace", rank)(g, g)


def variance_hessian_gn(
    trained: TrainedBNN, prefix: str, posterior: str, rank: int | None
) -> casadi.Function:
    """The ``CasadiBNN.var_hessian_gn`` Function of a group (physical x)."""
    xm = casadi.MX.sym("x", trained.n_inputs)
    xnm = _normalised(trained, xm)
    blocks = []
    for e in range(trained.n_networks):
        _, g = feature_function(trained, e)(xnm)
        jac = casadi.jacobian(g, xm)  # (P, n_in), through the normalisation
        q = covariance_form(trained, e, posterior, rank)
        blocks.append(2.0 * float(trained.y_std[e]) ** 2 * q(jac, jac))
    return casadi.Function(
        f"{prefix}_var_hessian_gn", [xm], [casadi.horzcat(*blocks)], ["x"], ["H"]
    )


class BatchedVariance:
    """The group at S points at once, numeric: X (n_in, S) [physical] -> var (E, S)
    [physical², incl. noise], and the mean with its x-Jacobian. The outputs and weight
    gradients G_e (P, S) come from the shared network definition on numpy
    (``functional.NUMPY_OPS``, all networks and points in one batched sweep), the
    epistemic part is the diagonal of the covariance form q(G_e, G_e) (``covariance_form``
    in numpy, BLAS products): much faster for a horizon of evaluations than an SX map, MX
    matrix products or the gradients from a CasADi map."""

    def __init__(
        self, trained: TrainedBNN, posterior: str, rank: int | None, prefix: str = ""
    ) -> None:
        self._trained = trained
        self._prefix = prefix
        self._features = [feature_function(trained, e) for e in range(trained.n_networks)]
        self._forms = [
            covariance_form(trained, e, posterior, rank, numeric=True)
            for e in range(trained.n_networks)
        ]
        self._noise = np.asarray(trained.noise_var, float)
        self._scale = np.asarray(trained.y_std, float) ** 2
        self._layers = [
            (np.asarray(w, float), np.asarray(b, float)[:, None, :])
            for w, b in zip(trained.w_mu, trained.b_mu, strict=True)
        ]
        self._x_mean = np.asarray(trained.x_mean, float)[:, None]
        self._x_std = np.asarray(trained.x_std, float)[:, None]
        self._y_mean = np.asarray(trained.y_mean, float)[:, None]
        self._y_std = np.asarray(trained.y_std, float)[:, None]
        self._jac_maps: dict[int, object] = {}
        self._compile: Callable[[casadi.Function], casadi.Function] | None = None
        self._compiled: dict[tuple[str, int], object] = {}

    def use_compiler(self, compile_function: Callable[[casadi.Function], casadi.Function]) -> None:
        """Evaluate every sweep by compiled CasADi maps from now on: ``compile_function``
        turns a Function into compiled code (``ControlModels.compile_function``). The
        maps are built from the same network definition (``feature_function``) as the
        numpy sweeps, the covariance products stay numpy's (``covariance_form``): the same
        values to round-off."""
        self._compile = compile_function
        self._compiled.clear()
        self._jac_maps.clear()

    def _point_functions(self) -> dict[str, casadi.Function]:
        """The per-point SX Functions of physical x (n_in, 1) the compiled sweeps map, from
        the shared network definition (``feature_function``): ``mean_jacobian`` x ->
        (mean (E,1), ∂mean/∂x (E,n_in)); ``features`` adds the weight gradients
        [g_e]_e (P, E) [normalised]; ``mean_hessian`` x -> [∇²mean_e]_e (n_in, E·n_in).
        The covariance products stay in numpy (BLAS): as C code their dense factors
        would be constants of up to E·P² entries, slow to build and no faster to run."""
        t = self._trained
        x = casadi.SX.sym("x", t.n_inputs)
        xn = _normalised(t, x)
        outs = [feat(xn) for feat in self._features]
        mean = casadi.vertcat(
            *[float(t.y_mean[e]) + float(t.y_std[e]) * y for e, (y, _) in enumerate(outs)]
        )
        dmean = casadi.jacobian(mean, x)
        grads = casadi.horzcat(*[g for _, g in outs])
        hess = casadi.horzcat(*[casadi.hessian(mean[e], x)[0] for e in range(mean.numel())])
        opts = {"cse": True}
        return {
            "mean_jacobian": casadi.Function("bnn_mean_jacobian_point", [x], [mean, dmean], opts),
            "features": casadi.Function("bnn_features_point", [x], [mean, dmean, grads], opts),
            "mean_hessian": casadi.Function("bnn_mean_hessian_point", [x], [hess], opts),
        }

    def _compiled_map(self, kind: str, n_points: int):
        """The compiled map of the point Function ``kind`` over ``n_points`` points, on
        zero-copy buffers."""
        key = (kind, n_points)
        if key not in self._compiled:
            from himpc_cli.control.buffered import BufferedFunction  # generic CasADi helper

            if "points" not in self.__dict__:
                self.points = self._point_functions()
            fn = self.points[kind].map(n_points)
            prefix = f"{self._prefix}_" if self._prefix else ""
            ins = fn.mx_in()
            named = casadi.Function(f"{prefix}{kind}_{n_points}", ins, fn.call(ins))
            self._compiled[key] = BufferedFunction(self._compile(named))
        return self._compiled[key]

    def _mean_jacobian_compiled(self, x: np.ndarray, kind: str) -> list[np.ndarray]:
        x = np.asarray(x, float)
        e, n_in, n_pts = len(self._forms), x.shape[0], x.shape[1]
        outs = self._compiled_map(kind, n_pts)(x)
        dmean = np.asarray(outs[1]).reshape(e, n_pts, n_in)
        return [np.array(outs[0], float).reshape(e, n_pts), dmean, *(np.array(o) for o in outs[2:])]

    def mean_jacobian(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """At S points X (n_in, S) [physical]: (mean (E, S), ∂mean/∂x (E, S, n_in))."""
        if self._compile is not None:
            mean, dmean = self._mean_jacobian_compiled(x, "mean_jacobian")
            return mean, dmean
        mean, dmean, _ = self.features(x)
        return mean, dmean

    def features(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """At S points X (n_in, S) [physical]: (mean (E, S) [physical], ∂mean/∂x
        (E, S, n_in) [physical], weight gradients g (E, S, P) [normalised])."""
        xn = ((np.asarray(x, float) - self._x_mean) / self._x_std).T  # (S, n_in)
        batch = np.broadcast_to(xn, (len(self._forms), *xn.shape))
        y, g, dy = mlp_output_gradients(batch, self._layers, NUMPY_OPS)
        mean = self._y_mean + self._y_std * y[..., 0]
        return mean, self._y_std[:, :, None] * dy / self._x_std.T[None], g

    def mean_hessian(self, x: np.ndarray) -> np.ndarray:
        """∂²mean/∂x² (E, S, n_in, n_in) [physical] at S points X (n_in, S)."""
        if self._compile is not None:
            x = np.asarray(x, float)
            e, n_in, n_pts = len(self._forms), x.shape[0], x.shape[1]
            out = np.asarray(self._compiled_map("mean_hessian", n_pts)(x)[0])
            return out.reshape(n_in, n_pts, e, n_in).transpose(2, 1, 0, 3).copy()
        xn = ((np.asarray(x, float) - self._x_mean) / self._x_std).T  # (S, n_in)
        batch = np.broadcast_to(xn, (len(self._forms), *xn.shape))
        scale = 1.0 / self._x_std[:, 0]
        hess = mlp_input_hessian(batch, self._layers)
        return self._y_std[:, :, None, None] * hess * np.multiply.outer(scale, scale)

    def _epistemic(self, g: np.ndarray) -> np.ndarray:
        """Diagonal of q_e(G_e, G_e) per network, g (E, S, P) -> (E, S) [normalised]."""
        return np.stack(
            [np.diag(q(gt, gt)) for q, gt in zip(self._forms, g.transpose(0, 2, 1), strict=True)]
        )

    def mean_jacobian_var(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """At S points X (n_in, S): (mean (E, S), ∂mean/∂x (E, S, n_in), var (E, S))."""
        if self._compile is not None:
            mean, dmean, grads = self._mean_jacobian_compiled(x, "features")
            n_pts, n_net = mean.shape[1], mean.shape[0]
            g = grads.reshape(-1, n_pts, n_net).transpose(2, 1, 0)  # (E, S, P)
        else:
            mean, dmean, g = self.features(x)
        return mean, dmean, self._noise[:, None] + self._scale[:, None] * self._epistemic(g)

    def prepare_compiled(self, n_points: int, kinds: tuple[str, ...]) -> None:
        """Build (or load) the compiled maps ``kinds`` (``mean_jacobian``, ``features``,
        ``mean_hessian``, ``derivatives``) for ``n_points`` now,
        not in the first call; nothing without ``use_compiler``."""
        if self._compile is not None:
            for kind in kinds:
                if kind == "derivatives":
                    self._gradient_jacobians(n_points)
                else:
                    self._compiled_map(kind, n_points)

    def prepare(self, n_points: int) -> None:
        """Build the CasADi map of ``derivatives`` for ``n_points`` now, not in the first
        call (a controller's first step)."""
        self._gradient_jacobians(n_points)

    def _gradient_jacobians(self, n_points: int):
        """X (n_in, S) -> per network (G_e (P, S), ∂G_e/∂x (P, S·n_in), point-major)."""
        if n_points not in self._jac_maps:
            from himpc_cli.control.buffered import BufferedFunction  # generic CasADi helper

            t = self._trained
            x = casadi.SX.sym("x", t.n_inputs)
            outs = []
            for feat in self._features:
                g = feat(_normalised(t, x))[1]
                outs += [g, casadi.jacobian(g, x)]
            point = casadi.Function("weight_gradient_jacobians", [x], outs, {"cse": True})
            fn = point.map(n_points)
            if self._compile is not None:
                ins = fn.mx_in()
                prefix = f"{self._prefix}_" if self._prefix else ""
                name = f"{prefix}weight_gradient_jacobians_{n_points}"
                fn = self._compile(casadi.Function(name, ins, fn.call(ins)))
            self._jac_maps[n_points] = BufferedFunction(fn)
        return self._jac_maps[n_points]

    def derivatives(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """At S points X (n_in, S) [physical]: (var (E, S), ∂var/∂x (E, S, n_in),
        H (E, S, n_in, n_in)), H the Gauss-Newton part 2 s² Jᵀ Σ J of ∇²ₓ var with
        J = ∂g/∂x (``CasadiBNN.var_hessian_gn``), all from one covariance-form product per
        network of Z = [g_s, J_s]_s (P, S (1 + n_in))."""
        x = np.asarray(x, float)
        n_in, n_pts = x.shape
        outs = self._gradient_jacobians(n_pts)(x)
        width = 1 + n_in
        var = np.empty((len(self._forms), n_pts))
        dvar = np.empty((len(self._forms), n_pts, n_in))
        hess = np.empty((len(self._forms), n_pts, n_in, n_in))
        for e, q in enumerate(self._forms):
            g, jac = outs[2 * e], outs[2 * e + 1].reshape(-1, n_pts, n_in)
            z = np.concatenate([g.T[:, :, None], jac.transpose(1, 0, 2)], axis=2)  # (S, P, w)
            z = z.transpose(1, 0, 2).reshape(g.shape[0], n_pts * width)
            gram = q(z, z).reshape(n_pts, width, n_pts, width)
            blocks = gram[np.arange(n_pts), :, np.arange(n_pts), :]  # (S, w, w)
            var[e] = self._noise[e] + self._scale[e] * blocks[:, 0, 0]
            dvar[e] = 2.0 * self._scale[e] * blocks[:, 0, 1:]
            hess[e] = 2.0 * self._scale[e] * blocks[:, 1:, 1:]
        return var, dvar, hess

    def __call__(self, x: np.ndarray) -> np.ndarray:
        return self.mean_jacobian_var(x)[2]


def _functions(prefix: str, x: casadi.SX | casadi.MX, mean: list, var: list) -> CasadiBNN:
    m, v = casadi.vertcat(*mean), casadi.vertcat(*var)
    opts = {"cse": True} if isinstance(x, casadi.SX) else {}
    return CasadiBNN(
        mean=casadi.Function(f"{prefix}_mean", [x], [m], ["x"], ["mean"], opts),
        var=casadi.Function(f"{prefix}_var", [x], [v], ["x"], ["var"], opts),
        mean_var=casadi.Function(f"{prefix}_mean_var", [x], [m, v], ["x"], ["mean", "var"], opts),
    )


def export_casadi(
    trained: TrainedBNN,
    prefix: str = "bnn",
    posterior: str = "meanfield",
    rank: int | None = None,
) -> CasadiBNN:
    """Build the mean/variance Functions (normalisation folded in) for a group.

    ``rank`` (laplace only): None = each network's stored rank; >= P = the exact form.
    """
    if posterior not in ("meanfield", "laplace"):
        raise ValueError(f"unknown posterior {posterior!r} (known: meanfield, laplace)")
    n_in = trained.n_inputs
    ys = [float(v) for v in trained.y_std]
    ym = [float(v) for v in trained.y_mean]
    nv = [float(v) for v in trained.noise_var]
    x = casadi.SX.sym("x", n_in)
    xn = _normalised(trained, x)
    means, variances = [], []
    for e in range(trained.n_networks):
        y_n, epi_n = network_sx(trained, e, xn)
        means.append(ym[e] + ys[e] * y_n)
        variances.append(nv[e] + ys[e] ** 2 * epi_n)
    sx = _functions(prefix, x, means, variances)
    hess = variance_hessian_gn(trained, prefix, posterior, rank)
    stats = (np.asarray(trained.x_mean, float).copy(), np.asarray(trained.x_std, float).copy())
    batch = BatchedVariance(trained, posterior, rank, prefix)
    if posterior == "meanfield":
        return CasadiBNN(sx.mean, sx.var, sx.mean_var, hess, *stats, var_batch=batch)
    # one MX Function per network, called from the group's: the x-Jacobian of the group
    # then differentiates each call separately (about 4x cheaper than one flat graph)
    xm = casadi.MX.sym("x", n_in)
    xnm = _normalised(trained, xm)
    means_m, variances_m = [], []
    for e in range(trained.n_networks):
        y_n, g = feature_function(trained, e)(xnm)
        var_e = nv[e] + ys[e] ** 2 * laplace_epistemic(trained, e, g, rank)
        net = casadi.Function(f"{prefix}_net{e}", [xm], [ym[e] + ys[e] * y_n, var_e])
        m_e, v_e = net(xm)
        means_m.append(m_e)
        variances_m.append(v_e)
    mx = _functions(prefix, xm, means_m, variances_m)
    return CasadiBNN(sx.mean, mx.var, mx.mean_var, hess, *stats, var_batch=batch)


def evaluate_casadi(fn: casadi.Function, x: np.ndarray) -> np.ndarray:
    """Evaluate a single-output x -> (E, 1) Function on many rows: x (N, n_in) -> (N, E)."""
    xa = np.asarray(x, dtype=np.float64)
    fm = fn.map(xa.shape[0])
    return np.asarray(fm(xa.T)).T
