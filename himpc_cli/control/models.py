"""The learned models the controllers use, as CasADi SX Functions (paper eq. 4a-4b).

Kinematic model (eq. 4a), θ (n,1) [rad]:
    P̃(θ) = P_app(θ) + P_err(θ) [m] (3,1),   σ_P²(θ) [m²] (3,1)
    with P_app the approximate DH model and P_err, σ_P² the kinematic BNN group's mean and
    linearised variance (β⁻¹ + gᵀA⁻¹g, eq. 3).
Dynamic model (eq. 4b), x = [θ; θ̇] (2n,1) [rad, rad/s]:
    Γ̃(x) [N·m] (n,1),   σ_τ²(x) [(N·m)²] (n,1),   σ_τ = √σ_τ² [N·m].
Linearised dynamic model about x₀ (the paper's choice for code generation):
    Γ̃(x) ≈ Γ̃(x₀) + ∂Γ̃/∂x(x₀) (x − x₀),   σ_τ(x) ≈ σ_τ(x₀) + ∂σ_τ/∂x(x₀) (x − x₀).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from functools import cached_property

import casadi as ca
import numpy as np

from himpc_cli.bnn import CasadiBNN, TrainedBNN
from himpc_cli.control.buffered import BufferedFunction
from himpc_cli.control.compiled import FunctionCompiler
from himpc_cli.robot.mathops import CASADI
from himpc_cli.robot.model import RobotModel


@dataclass(frozen=True)
class Bounds:
    """Symmetric bounds of the active motors, each (n,)."""

    position: np.ndarray
    """±θ_M [rad]."""
    velocity: np.ndarray
    """±θ̇_M [rad/s]."""
    torque: np.ndarray
    """±τ_M [N·m]."""

    @classmethod
    def from_robot(cls, robot: RobotModel) -> Bounds:
        return cls(robot.position_bounds, robot.velocity_bounds, robot.torque_bounds)


class ControlModels:
    """P̃, σ_P², Γ̃, σ_τ as SX Functions built from the robot and the two BNN groups.

    ``kinematic``/``dynamic``: a ``TrainedBNN`` or its ``CasadiBNN`` export; the kinematic
    group has n inputs and 3 outputs (P_err x, y, z), the dynamic group 2n inputs and n
    outputs (motor torques). ``posterior`` (``meanfield``, ``laplace``, None = each group's
    default) selects the posterior of both ``TrainedBNN`` groups, so σ_P² and σ_τ (the 3σ
    torque tightening) come from the same one; ``laplace`` uses each group's stored
    truncation rank. ``ValueError`` if a group lacks it.
    """

    def __init__(
        self,
        robot: RobotModel,
        kinematic: TrainedBNN | CasadiBNN,
        dynamic: TrainedBNN | CasadiBNN,
        bounds: Bounds | None = None,
        posterior: str | None = None,
        dynamic_posterior: str | None = None,
        compiler: FunctionCompiler | None = None,
    ) -> None:
        self.robot = robot
        self.compiler = compiler
        """Compiles the numeric Functions (``compiled.py``); None: interpreted."""
        self.n = robot.n_motors
        self.bounds = bounds or Bounds.from_robot(robot)
        self.kin = (
            kinematic.to_casadi(posterior) if isinstance(kinematic, TrainedBNN) else kinematic
        )
        dyn_posterior = posterior if dynamic_posterior is None else dynamic_posterior
        self.dyn = dynamic.to_casadi(dyn_posterior) if isinstance(dynamic, TrainedBNN) else dynamic
        if self.kin.mean.size1_in(0) != self.n or self.kin.mean.size1_out(0) != 3:
            raise ValueError(
                f"kinematic model must map {self.n} motor positions to 3 tip "
                f"errors, got {self.kin.mean.size1_in(0)} -> "
                f"{self.kin.mean.size1_out(0)}"
            )
        if self.dyn.mean.size1_in(0) != 2 * self.n or self.dyn.mean.size1_out(0) != self.n:
            raise ValueError(
                f"dynamic model must map {2 * self.n} inputs [θ, θ̇] to {self.n} "
                f"torques, got {self.dyn.mean.size1_in(0)} -> "
                f"{self.dyn.mean.size1_out(0)}"
            )
        if compiler is not None:  # the numeric sweeps of both groups as compiled maps
            for batch in (self.kin.var_batch, self.dyn.var_batch):
                if batch is not None and hasattr(batch, "use_compiler"):
                    batch.use_compiler(self.compile_function)
        # numeric Functions: SX for SX-only models (meanfield, analytic); MX when a group's
        # variance is an MX Function (laplace: dense factor products stay matrix nodes
        # instead of expanding to ~10^5-10^6 SX nodes)
        sx_only = all(
            f.is_a("SXFunction") for f in (self.kin.mean, self.kin.var, self.dyn.mean, self.dyn.var)
        )
        self._sym = ca.SX.sym if sx_only else ca.MX.sym
        self._opts = {"cse": True} if sx_only else {}
        # MX: reverse mode differentiates each network's call once (not once per input)
        self._jac = {} if sx_only else {"allow_forward": False}

    # ------------------------------------------------------------ compiled code
    def compile_function(self, fn: ca.Function) -> ca.Function:
        """``fn`` compiled by ``compiler`` (the same Function without one)."""
        return fn if self.compiler is None else self.compiler.compile(fn)

    def prepare_compiled(self, n_stages: int) -> None:
        """Build (or load) the compiled BNN sweeps a horizon of ``n_stages`` evaluates, so
        that no build falls into a control step (nothing without a ``compiler``)."""
        for batch, kinds in (
            (self.kin.var_batch, ("mean_jacobian", "features", "mean_hessian")),
            (self.dyn.var_batch, ("features",)),
        ):
            if self.compiler is not None and hasattr(batch, "prepare_compiled"):
                batch.prepare_compiled(n_stages, kinds)

    def numeric(self, fn: ca.Function) -> BufferedFunction:
        """``fn`` (compiled with a ``compiler``) on zero-copy numpy buffers."""
        return BufferedFunction(self.compile_function(fn))

    # ------------------------------------------- symbolic pieces (SX, or MX symbols)
    def tip_sx(self, theta: ca.SX) -> ca.SX:
        """P̃(θ) [m] (3,1) as an SX expression of θ (n,1)."""
        return self.robot.approx.tip_position(theta, CASADI) + self.kin.mean(theta)

    def tip_var_sx(self, theta: ca.SX) -> ca.SX:
        """σ_P²(θ) [m²] (3,1)."""
        return _inline(self.kin.var, theta)[0]

    def torque_sx(self, theta: ca.SX, theta_dot: ca.SX) -> tuple[ca.SX, ca.SX]:
        """(Γ̃, σ_τ) [N·m] (n,1) each at (θ, θ̇)."""
        mean, var = _inline(self.dyn.mean_var, ca.vertcat(theta, theta_dot))
        return mean, ca.sqrt(var)

    # ----------------------------------------------------------- numeric Functions
    @cached_property
    def tip(self) -> ca.Function:
        """θ (n,1) -> (P̃ (3,1) [m], σ_P² (3,1) [m²], ∂P̃/∂θ (3,n) [m/rad])."""
        th = self._sym("theta", self.n)
        p = self.tip_sx(th)
        return ca.Function(
            "tip_model",
            [th],
            [p, self.tip_var_sx(th), ca.jacobian(p, th)],
            ["theta"],
            ["p", "var", "J"],
            self._opts,
        )

    @cached_property
    def torque(self) -> ca.Function:
        """x = [θ; θ̇] (2n,1) -> (Γ̃ (n,1), σ_τ (n,1)) [N·m]."""
        x = self._sym("x", 2 * self.n)
        mean, std = self.torque_sx(x[: self.n], x[self.n :])
        return ca.Function("torque_model", [x], [mean, std], ["x"], ["tau", "std"], self._opts)

    @cached_property
    def torque_linearisation(self) -> ca.Function:
        """x₀ (2n,1) -> (Γ̃(x₀) (n,1), ∂Γ̃/∂x (n,2n), σ_τ(x₀) (n,1), ∂σ_τ/∂x (n,2n))."""
        x = self._sym("x", 2 * self.n)
        mean, std = self.torque_sx(x[: self.n], x[self.n :])
        return ca.Function(
            "torque_lin",
            [x],
            [mean, ca.jacobian(mean, x, self._jac), std, ca.jacobian(std, x, self._jac)],
            ["x"],
            ["tau", "dtau", "std", "dstd"],
            self._opts,
        )

    @cached_property
    def torque_linearisation_along(self) -> ca.Function:
        """As ``torque_linearisation`` but with ∂σ_τ/∂x = 0: for the per-stage
        linearisation along a plan, where σ_τ is taken at each stage's own point (its slope
        is a second-order correction there and costs ~4× the rest to evaluate)."""
        x = ca.SX.sym("x", 2 * self.n)
        mean, std = self.torque_sx(x[: self.n], x[self.n :])
        return ca.Function(
            "torque_lin_along",
            [x],
            [mean, ca.jacobian(mean, x), std, ca.SX(self.n, 2 * self.n)],
            ["x"],
            ["tau", "dtau", "std", "dstd"],
            {"cse": True},
        )

    def linearisation_map(self, n_stages: int) -> Callable[[np.ndarray], list[np.ndarray]]:
        """``torque_linearisation_along`` at ``n_stages`` points x (2n, n_stages)
        -> (Γ̃ (n, S), ∂Γ̃/∂x (n, 2nS), σ_τ (n, S), ∂σ_τ/∂x (n, 2nS)), numeric.

        With the group's numeric batch (``CasadiBNN.var_batch``, either posterior) all of
        it comes from one numpy sweep of the shared network definition: the same values as
        the SX map, in a fraction of its time; models without one (analytic stand-ins)
        use the SX map."""
        cache = self.__dict__.setdefault("_linearisation_maps", {})
        if n_stages not in cache:
            if self.dyn.var_batch is None:
                cache[n_stages] = self.numeric(self.torque_linearisation_along.map(n_stages))
            else:
                zeros = np.zeros((self.n, 2 * self.n * n_stages))
                batch = self.dyn.var_batch

                def along(xs: np.ndarray) -> list[np.ndarray]:
                    tau, dtau, var = batch.mean_jacobian_var(xs)
                    return [tau, dtau.reshape(self.n, -1), np.sqrt(var), zeros]

                cache[n_stages] = along
        return cache[n_stages]

    def linearise_along(self, x: np.ndarray) -> list[np.ndarray]:
        """``linearisation_map(S)(x)`` for the S points x (2n, S), own copies; the last
        two results are kept, since in one Hi-MPC step the primary and the secondary
        usually linearise along the same shifted plan."""
        key = (x.shape, x.tobytes())
        cache = self.__dict__.setdefault("_recent_linearisations", {})
        if key not in cache:
            if len(cache) >= 2:
                cache.pop(next(iter(cache)))
            cache[key] = [np.array(a, float) for a in self.linearisation_map(x.shape[1])(x)]
        return [a.copy() for a in cache[key]]

    def velocity_envelope(
        self, k: float, floor: float = 0.0
    ) -> tuple[np.ndarray, np.ndarray] | None:
        """(lo, hi) [rad/s] (n,) each: the dynamic BNN's training velocities mean ±
        max(k std, ``floor`` [rad/s]), None if the group does not carry its input
        statistics or k <= 0."""
        mean, std = self.dyn.input_mean, self.dyn.input_std
        if k <= 0.0 or mean is None or std is None:
            return None
        mean, std = np.asarray(mean, float)[self.n :], np.asarray(std, float)[self.n :]
        half = np.maximum(k * std, float(floor))
        return mean - half, mean + half

    def _symbolic_tip_part(self, theta: ca.SX) -> ca.SX:
        """The part of P̃(θ) [m] (3,1) the SX maps along a horizon hold: P_app alone when
        the kinematic group has a numeric batch (P_err then comes from numpy), else P̃."""
        if self.kin.var_batch is None:
            return self.tip_sx(theta)
        return self.robot.approx.tip_position(theta, CASADI)

    def tip_jacobian_map(
        self, n_stages: int
    ) -> Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]]:
        """θ (n, S) -> (P̃ (3, S) [m], ∂P̃/∂θ (3, nS) [m/rad], blocks per stage), numeric:
        the tip model without its variance, for projections onto a tip target. With the
        kinematic group's numeric batch, P_app and its Jacobian come from an SX map and
        P_err with its Jacobian from numpy (faster than one SX map of both)."""
        cache = self.__dict__.setdefault("_tip_jacobian_maps", {})
        if n_stages not in cache:
            th = ca.SX.sym("theta", self.n)
            batch = self.kin.var_batch
            p = self._symbolic_tip_part(th)
            fn = self.numeric(
                ca.Function("tip_jacobian", [th], [p, ca.jacobian(p, th)], {"cse": True}).map(
                    n_stages
                )
            )
            if batch is None:
                cache[n_stages] = fn
            else:

                def tips(theta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
                    theta = np.asarray(theta, float).reshape(self.n, n_stages)
                    p_app, j_app = fn(theta)
                    p_err, j_err = batch.mean_jacobian(theta)
                    tip = p_app.reshape(3, n_stages) + p_err
                    jac = j_app + j_err.reshape(3, -1)
                    return (tip[:, 0] if n_stages == 1 else tip), jac

                cache[n_stages] = tips
        return cache[n_stages]

    def tip_curvature_map(self, n_stages: int) -> Callable[[np.ndarray, np.ndarray], np.ndarray]:
        """(θ (n, S), λ (3, S)) -> ∇²_θ λ_kᵀ P̃(θ_k) (S, n, n) [m/rad² per unit of λ]:
        the task equality's curvature along a horizon. With the kinematic group's numeric
        batch the BNN's part is the closed-form input Hessian in numpy beside an SX map of
        P_app's (faster than one SX map of both); else one SX map."""
        cache = self.__dict__.setdefault("_tip_curvature_maps", {})
        if n_stages not in cache:
            th, lam = ca.SX.sym("theta", self.n), ca.SX.sym("lam", 3)
            batch = self.kin.var_batch
            p = self._symbolic_tip_part(th)
            hess, _ = ca.hessian(ca.dot(lam, p), th)
            fn = self.numeric(
                ca.Function("task_curvature", [th, lam], [hess], {"cse": True}).map(n_stages)
            )
            n = self.n

            def curvature(theta: np.ndarray, lam_k: np.ndarray) -> np.ndarray:
                theta = np.asarray(theta, float).reshape(n, n_stages)
                lam_k = np.asarray(lam_k, float).reshape(3, n_stages)
                out = fn(theta, lam_k)[0].reshape(n, n_stages, n).transpose(1, 0, 2)
                if batch is not None:
                    out = out + np.einsum("ak,akij->kij", lam_k, batch.mean_hessian(theta))
                return out

            cache[n_stages] = curvature
        return cache[n_stages]

    def tip_numeric(self, theta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(P̃ (3,), σ_P² (3,)) at θ (n,)."""
        p, var, _ = self.tip(np.asarray(theta, float))
        return np.asarray(p).ravel(), np.asarray(var).ravel()

    def torque_numeric(
        self, theta: np.ndarray, theta_dot: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """(Γ̃ (n,), σ_τ (n,)) [N·m] at (θ, θ̇)."""
        tau, std = self.torque(np.concatenate([theta, theta_dot]))
        return np.asarray(tau).ravel(), np.asarray(std).ravel()

    @cached_property
    def stage_eval(self) -> ca.Function:
        """(θ_k, θ̇_k, θ_{k+1}) -> (P̃(θ_{k+1}), σ_P²(θ_{k+1}), Γ̃(θ_k, θ̇_k), σ_τ(θ_k, θ̇_k))."""
        th = self._sym("theta", self.n)
        thd = self._sym("theta_dot", self.n)
        nxt = self._sym("theta_next", self.n)
        tau, std = self.torque_sx(th, thd)
        return ca.Function(
            "stage_eval",
            [th, thd, nxt],
            [self.tip_sx(nxt), self.tip_var_sx(nxt), tau, std],
            self._opts,
        )

    def _stage_map(self, n_stages: int) -> Callable[..., list[np.ndarray]]:
        """``stage_eval`` at ``n_stages`` stages (columns), numeric. With both groups'
        numeric batches (``var_batch``) only P̃ comes from an SX map and Γ̃, σ_P², σ_τ
        from numpy (faster than the SX map of the whole stage); otherwise the SX map of
        ``stage_eval``."""
        cache = self.__dict__.setdefault("_stage_maps", {})
        if n_stages not in cache:
            if self.kin.var_batch is None or self.dyn.var_batch is None:
                cache[n_stages] = self.numeric(self.stage_eval.map(n_stages))
            else:
                th = ca.SX.sym("theta", self.n)
                tips = self.numeric(
                    ca.Function("stage_tips", [th], [self.tip_sx(th)], {"cse": True}).map(n_stages)
                )
                kin_var, dyn = self.kin.var_batch, self.dyn.var_batch

                def stages(
                    theta: np.ndarray, theta_dot: np.ndarray, theta_next: np.ndarray
                ) -> list[np.ndarray]:
                    tau, _, var = dyn.mean_jacobian_var(np.vstack([theta, theta_dot]))
                    return [tips(theta_next)[0].copy(), kin_var(theta_next), tau, np.sqrt(var)]

                cache[n_stages] = stages
        return cache[n_stages]

    def evaluate_plan(
        self, theta: np.ndarray, theta_dot: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Full-BNN outputs along a plan θ_0..θ_N (N+1, n), θ̇_0..θ̇_{N−1} (N, n) ->
        P̃(θ_1..θ_N) (N,3), σ_P² (N,3), Γ̃(θ_k, θ̇_k) (N,n), σ_τ (N,n)."""
        theta = np.atleast_2d(theta)
        theta_dot = np.atleast_2d(theta_dot)
        out = self._stage_map(theta_dot.shape[0])(theta[:-1].T, theta_dot.T, theta[1:].T)
        return tuple(o.T.copy() for o in out)  # type: ignore[return-value]


def _inline(fn: ca.Function, x: ca.SX | ca.MX) -> list:
    """``fn(x)`` with an MX Function's body inlined into an MX graph, so derivatives see
    its per-network calls separately (SX arguments expand it anyway)."""
    if isinstance(x, ca.MX) and fn.is_a("MXFunction"):
        return fn.call([x], True, False)
    return fn.call([x])


def analytic_bnn(n_in: int, mean: ca.SX, var: ca.SX, x: ca.SX, prefix: str) -> CasadiBNN:
    """A ``CasadiBNN`` from closed-form SX expressions of x (n_in,1) (tests, benchmarks)."""
    if x.numel() != n_in:
        raise ValueError(f"analytic model needs {n_in} inputs")
    return CasadiBNN(
        mean=ca.Function(f"{prefix}_mean", [x], [mean]),
        var=ca.Function(f"{prefix}_var", [x], [var]),
        mean_var=ca.Function(f"{prefix}_mean_var", [x], [mean, var]),
    )


def analytic_models(
    robot: RobotModel,
    *,
    tip_noise_std: float = 1e-4,
    tip_var_center: np.ndarray | None = None,
    tip_var_gain: float = 0.0,
    tip_var_scale: np.ndarray | None = None,
    torque_damping: float = 0.05,
    torque_std: float = 0.03,
    bounds: Bounds | None = None,
) -> ControlModels:
    """Closed-form stand-ins for the two BNN groups (for tests and benchmarks):

    P_err = 0 (P̃ = P_app) with σ_P² = σ₀² (1 + gain ‖(θ − c) / scale‖²) per axis [m²];
    Γ̃ = damping · θ̇ [N·m] and σ_τ = ``torque_std`` constant [N·m].
    """
    n = robot.n_motors
    th = ca.SX.sym("theta", n)
    c = np.zeros(n) if tip_var_center is None else np.asarray(tip_var_center, float)
    scale = robot.position_bounds if tip_var_scale is None else np.asarray(tip_var_scale, float)
    dist2 = ca.sumsqr((th - c) / scale)
    kin = analytic_bnn(
        n, ca.SX.zeros(3), tip_noise_std**2 * (1 + tip_var_gain * dist2) * ca.DM.ones(3), th, "kin"
    )
    x = ca.SX.sym("x", 2 * n)
    dyn = analytic_bnn(
        2 * n, torque_damping * x[n:], torque_std**2 * ca.DM.ones(n) + 0 * x[:n], x, "dyn"
    )
    return ControlModels(robot, kin, dyn, bounds)
