"""Hysteresis-aware tracking (beyond the paper, its stated future work): the controllers
with a kinematic BNN that also takes each motor's last command direction.

``bnn=micro_iges_real_dir`` learns P_err(θ, d) with d ∈ {−1, +1}^n the direction of each
motor's last command move (``collection/hysteresis.py``), which the controller knows
exactly: its own commands. The controllers' models are functions of θ alone (the MPCs'
optimisation problems are built once, with θ their only model input), so the direction
is held at the measured one over the horizon: for each direction vector d the group is
fixed at d (``fix_inputs``: P_err(·, d), σ_P²(·, d) and the Gauss-Newton variance Hessian's
θ block), a ``ControlModels`` and the configured controller are built for it (lazily; at
most 2^n), and ``DirectionHeldController`` steps the controller of the current d
(``DirectionTracker``: a flip needs ``REVERSAL_TRAVEL`` of command travel back). A
controller switched to is reset first (its warm start and plan belong to the other
branch of the hysteresis), so a reversal costs a cold start. ``DirectionModels`` hands
the loop the models of the current d (predictions recorded at the measured state use
the direction of the move that led there, as in the training data).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import casadi as ca
import numpy as np

from himpc_cli.bnn import CasadiBNN
from himpc_cli.collection.hysteresis import TOLERANCE
from himpc_cli.control import ControlModels
from himpc_cli.errors import UserError
from himpc_cli.models.artifact import LearnedModel
from himpc_cli.robot.model import RobotModel
from himpc_cli.tracking.config import ControllerConfig
from himpc_cli.tracking.setup import Controller, check_motor_weights, make_controller

DIRECTION_PREFIX = "theta_dir_"
"""Dataset column prefix of the command directions (``theta_dir_{i}``)."""


def has_direction_inputs(model: LearnedModel) -> bool:
    """Whether the model's kinematic group takes command directions among its inputs."""
    group = model.groups.get("kinematic")
    return group is not None and any(c.startswith(DIRECTION_PREFIX) for c in group.columns.inputs)


def _check_layout(model: LearnedModel, n: int) -> None:
    inputs = list(model.groups["kinematic"].columns.inputs)
    expected = [f"theta_{i}" for i in range(n)] + [f"{DIRECTION_PREFIX}{i}" for i in range(n)]
    if inputs != expected:
        raise UserError(
            f"model {model.model_id}: a direction-aware kinematic group must take "
            f"{expected} in this order, got {inputs}"
        )


def _fixed(fn: ca.Function, n: int, tail: np.ndarray, name: str) -> ca.Function:
    """θ (n,1) -> fn([θ; tail]) as a Function of the same kind (SX or MX)."""
    sym = ca.SX.sym if fn.is_a("SXFunction") else ca.MX.sym
    theta = sym("x", n)
    outputs = fn.call([ca.vertcat(theta, ca.DM(tail))])
    opts = {"cse": True} if fn.is_a("SXFunction") else {}
    return ca.Function(name, [theta], outputs, ["x"], fn.name_out(), opts)


def fix_inputs(bnn: CasadiBNN, n: int, direction: np.ndarray) -> CasadiBNN:
    """The group's Functions of x = [θ; d] (2n inputs) at d = ``direction`` (n,): mean,
    variance and the θ blocks of the Gauss-Newton variance Hessian, Functions of θ."""
    d = np.asarray(direction, float)
    tag = "".join("p" if v > 0 else "m" for v in d)
    hessian = None
    if bnn.var_hessian_gn is not None:
        theta = ca.MX.sym("x", n)
        full = bnn.var_hessian_gn(ca.vertcat(theta, ca.DM(d)))  # (2n, E·2n)
        n_out = full.size2() // (2 * n)
        blocks = [full[:n, e * 2 * n : e * 2 * n + n] for e in range(n_out)]
        hessian = ca.Function(
            f"kin_{tag}_var_hessian_gn", [theta], [ca.horzcat(*blocks)], ["x"], ["H"]
        )
    return CasadiBNN(
        mean=_fixed(bnn.mean, n, d, f"kin_{tag}_mean"),
        var=_fixed(bnn.var, n, d, f"kin_{tag}_var"),
        mean_var=_fixed(bnn.mean_var, n, d, f"kin_{tag}_mean_var"),
        var_hessian_gn=hessian,
    )


REVERSAL_TRAVEL = 0.3
"""Command travel against the held direction after which a motor's d flips [rad]. The
training data's d flips at every reversal (``collection/hysteresis.py``), but its
reversals are those of whole circles; in closed loop, flipping on every small reversal
makes the held model jump by the hysteresis width at once, the controller answers the
jump and the command chatters (d would flip on most steps of a circle).
Physically the branch changes only once the motor has crossed the play: 0.3 rad is half
the emulated backlash (``backend.defects.backlash``); set it from a real robot's play."""


class DirectionTracker:
    """d (n,) ∈ {−1, +1}: each motor's command direction, a Schmitt trigger on the
    command: d_i flips once the command has moved ``travel`` [rad] back from its extreme
    in the held direction (travel 0: the sign of the last move, held through standstills,
    ``collection/hysteresis.py``'s rule)."""

    def __init__(self, n: int, travel: float = REVERSAL_TRAVEL) -> None:
        self.n = n
        self.travel = float(travel)
        self.reset()

    def reset(self) -> None:
        """Directions +1; the robot starts at home θ = 0 (the reference of the first move)."""
        self.direction = np.ones(self.n)
        self._extreme = np.zeros(self.n)
        self._previous = np.zeros(self.n)

    def update(self, command: np.ndarray) -> np.ndarray:
        """Fold in the latest accepted command [rad] (n,); returns d (a copy)."""
        command = np.asarray(command, float)
        if self.travel <= 0.0:
            step = command - self._previous
            self.direction = np.where(np.abs(step) > TOLERANCE, np.sign(step), self.direction)
        else:
            self._extreme = np.where(
                self.direction > 0,
                np.maximum(self._extreme, command),
                np.minimum(self._extreme, command),
            )
            back = (self._extreme - command) * self.direction  # travel against d (>= 0)
            flip = back > self.travel
            self.direction = np.where(flip, -self.direction, self.direction)
            self._extreme = np.where(flip, command, self._extreme)
        self._previous = command.copy()
        return self.direction.copy()


class DirectionModels:
    """The ``ControlModels`` of the current direction (every attribute delegates to them)."""

    def __init__(self, build: Callable[[tuple[float, ...]], ControlModels], n: int) -> None:
        self._build = build
        self._cache: dict[tuple[float, ...], ControlModels] = {}
        self.n = n
        self.key: tuple[float, ...] = (1.0,) * n
        self.select(self.key)

    def select(self, key: tuple[float, ...]) -> ControlModels:
        """Make the models of direction ``key`` current (built on first use)."""
        if key not in self._cache:
            self._cache[key] = self._build(key)
        self.key = key
        return self._cache[key]

    @property
    def current(self) -> ControlModels:
        """The models of the current direction."""
        return self._cache[self.key]

    def __getattr__(self, name: str) -> Any:
        return getattr(self.current, name)


class DirectionHeldController:
    """The configured controller, one per direction (see the module docstring); the
    ``Controller`` interface (``dt``, ``reset``, ``step``)."""

    def __init__(
        self, models: DirectionModels, make: Callable[[ControlModels], Controller]
    ) -> None:
        self.models = models
        self._make = make
        self._controllers: dict[tuple[float, ...], Controller] = {}
        self.tracker = DirectionTracker(models.n)
        self.switches = 0
        """Direction changes since the last reset [-]."""
        self.dt = float(self._controller(models.key).dt)

    def _controller(self, key: tuple[float, ...]) -> Controller:
        if key not in self._controllers:
            self._controllers[key] = self._make(self.models.select(key))
        self.models.select(key)
        return self._controllers[key]

    def reset(self) -> None:
        """Directions +1, every controller reset."""
        self.tracker.reset()
        self.switches = 0
        for controller in self._controllers.values():
            controller.reset()
        self.models.select((1.0,) * self.models.n)

    def step(self, state: Any, progress: Any) -> Any:
        """One control step with the controller of the measured direction."""
        if state.theta_cmd is not None:
            self.tracker.update(state.theta_cmd)
        key = tuple(float(v) for v in self.tracker.direction)
        if key != self.models.key:
            self.switches += 1
            controller = self._controller(key)
            controller.reset()
        else:
            controller = self._controller(key)
        return controller.step(state, progress)


def direction_control(
    model: LearnedModel,
    robot: RobotModel,
    cfg: ControllerConfig,
    posterior: str | None,
    dynamic_posterior: str | None,
) -> tuple[DirectionModels, DirectionHeldController]:
    """The models and the controller of a direction-aware model (``UserError`` for a bad
    layout or posterior, as ``control_models``)."""
    n = robot.n_motors
    _check_layout(model, n)
    check_motor_weights(cfg, n)
    kin_bnn, dyn_bnn = model.groups["kinematic"].bnn, model.groups["dynamic"].bnn
    try:
        kinematic = kin_bnn.to_casadi(posterior)
        dynamic = dyn_bnn.to_casadi(posterior if dynamic_posterior is None else dynamic_posterior)
    except ValueError as exc:
        raise UserError(f"model {model.model_id}: {exc}") from None

    def build(key: tuple[float, ...]) -> ControlModels:
        try:
            return ControlModels(robot, fix_inputs(kinematic, n, np.asarray(key)), dynamic)
        except ValueError as exc:
            raise UserError(
                f"model {model.model_id} does not fit robot '{robot.cfg.name}': {exc}"
            ) from None

    models = DirectionModels(build, n)
    return models, DirectionHeldController(models, lambda m: make_controller(cfg, m))
