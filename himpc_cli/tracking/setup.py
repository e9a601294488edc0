"""Everything a tracking run is built from: the model's lineage (robot, noise), the
learned models as CasADi Functions, the controller, the workspace check of the path and
the start posture of ``on_path`` paths.

The robot and the measurement noise of the simulation are the ones the model's training
data was collected with (``model.manifest['dataset_config']``, written by ``train-bnn``
from the dataset's saved config): a later stage rebuilds them from that record instead of
restating them as flags, so a run always simulates the robot the model was trained for.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from omegaconf import OmegaConf
from omegaconf.errors import OmegaConfBaseException

from himpc_cli.backends.config import NoiseConfig
from himpc_cli.control import ControlModels, HiMPC, PinvController, ReferencePath, make_observer
from himpc_cli.errors import UserError
from himpc_cli.models.artifact import LearnedModel
from himpc_cli.robot.config import RobotConfig
from himpc_cli.robot.ik import PostureIK, UnreachableTargetError
from himpc_cli.robot.model import RobotModel
from himpc_cli.tracking.config import ControllerConfig, TrackSettings

if TYPE_CHECKING:
    from himpc_cli.control.compiled import FunctionCompiler

Controller = HiMPC | PinvController


@dataclass
class Lineage:
    """The simulated world of a model: its robot and the measurement noise."""

    robot: RobotModel
    noise: NoiseConfig


def _structured(schema: type, values: Any, what: str) -> Any:
    try:
        merged = OmegaConf.merge(OmegaConf.structured(schema), values)
        return OmegaConf.to_object(merged)
    except OmegaConfBaseException as exc:
        raise UserError(f"{what}: does not match the current schema: {exc}") from None


def lineage_of(model: LearnedModel) -> Lineage:
    """Robot and noise of the data ``model`` was trained on; ``UserError`` if the model
    records none (e.g. imported data without a robot description) or the record
    disagrees with the model."""
    where = f"model {model.model_id}"
    data_cfg = model.manifest.get("dataset_config") or {}
    robot_values, noise_values = data_cfg.get("robot"), data_cfg.get("noise")
    if not isinstance(robot_values, dict) or not isinstance(noise_values, dict):
        raise UserError(
            f"{where} (dataset {model.manifest.get('lineage', {}).get('dataset')}) "
            "records no robot and noise config of its training data (imported "
            "data?); track needs a simulated robot description"
        )
    robot_cfg: RobotConfig = _structured(RobotConfig, robot_values, f"{where}: robot config")
    noise: NoiseConfig = _structured(NoiseConfig, noise_values, f"{where}: noise config")
    recorded = model.robot_name
    if recorded not in ("unknown", robot_cfg.name):
        raise UserError(
            f"{where} was trained on robot '{recorded}' but its dataset config "
            f"describes robot '{robot_cfg.name}'"
        )
    try:
        robot = RobotModel(robot_cfg)
    except ValueError as exc:
        raise UserError(f"{where}: robot config: {exc}") from None
    return Lineage(robot, noise)


def control_models(
    model: LearnedModel,
    robot: RobotModel,
    posterior: str | None = None,
    dynamic_posterior: str | None = None,
    compiler: FunctionCompiler | None = None,
) -> ControlModels:
    """P̃, σ_P², Γ̃, σ_τ of ``model`` for ``robot`` with ``posterior`` (``meanfield``,
    ``laplace``; None: the model's default) for both groups, their numeric functions
    compiled by ``compiler`` (None: interpreted); ``UserError`` if a group is
    missing, lacks that posterior (an artifact from before the Laplace fit) or its
    dimensions do not fit the robot's active motors."""
    missing = [g for g in ("kinematic", "dynamic") if g not in model.groups]
    if missing:
        raise UserError(
            f"model {model.model_id} has no {' and no '.join(missing)} group; "
            "track needs both the kinematic and the dynamic BNN (train on data "
            "with motor torques)"
        )
    chosen = {
        "kinematic": posterior,
        "dynamic": posterior if dynamic_posterior is None else dynamic_posterior,
    }
    for name in ("kinematic", "dynamic"):
        try:
            model.groups[name].bnn.resolve_posterior(chosen[name])
        except ValueError as exc:
            raise UserError(f"model {model.model_id}, {name} group: {exc}") from None
    try:
        return ControlModels(
            robot,
            model.groups["kinematic"].bnn,
            model.groups["dynamic"].bnn,
            posterior=posterior,
            dynamic_posterior=dynamic_posterior,
            compiler=compiler,
        )
    except ValueError as exc:
        raise UserError(
            f"model {model.model_id} does not fit robot '{robot.cfg.name}' "
            f"({robot.n_motors} active motors): {exc}"
        ) from None


def check_motor_weights(cfg: ControllerConfig, n_motors: int) -> None:
    """Every weight list has a length the robot accepts (``UserError`` naming the field)."""
    sizes = {
        "position": 3,
        "variance": 3,
        "torque": n_motors,
        "velocity": n_motors,
        "slack": n_motors,
        "slack_linear": n_motors,
    }
    mpcs = {"himpc": ("primary", "secondary"), "primary": ("primary",), "pinv": ()}[cfg.kind]
    for which in mpcs:
        weights = getattr(cfg, which).weights
        for name, n in sizes.items():
            values = list(getattr(weights, name))
            if len(values) not in (1, n):
                per = "tip axis" if name in ("position", "variance") else "motor"
                raise UserError(
                    f"controller.{which}.weights.{name}: needs 1 or {n} entries "
                    f"(one per {per}), got {len(values)}"
                )


def controller_compiler(
    cfg: ControllerConfig, store_root: Path, model_id: str
) -> FunctionCompiler | None:
    """The compiler of ``cfg.compiled`` with its cache beside the model,
    ``<store root>/.compiled/<model id>/`` (None: interpreted); ``UserError`` for
    ``compiled=on`` without a C compiler."""
    from himpc_cli.control.compiled import CACHE_FOLDER, CompileError, make_compiler

    try:
        return make_compiler(
            str(cfg.compiled), Path(store_root) / CACHE_FOLDER / model_id, list(cfg.compile_flags)
        )
    except (CompileError, ValueError) as exc:
        raise UserError(f"controller.compiled: {exc}") from None


def make_controller(cfg: ControllerConfig, models: ControlModels) -> Controller:
    """Hi-MPC, the primary MPC alone, or the pseudo-inverse controller, with the tip
    disturbance observer when ``cfg.feedback`` is ``tip``."""
    check_motor_weights(cfg, models.n)
    try:
        observer = make_observer(cfg.feedback, cfg.observer, cfg.dt)
        if cfg.kind == "pinv":
            return PinvController(models, cfg.pinv, observer, cfg.command_margin)
        return HiMPC(models, cfg.himpc_config(), observer)
    except ValueError as exc:
        raise UserError(f"controller: {exc}") from None
    except RuntimeError as exc:  # a failed C build of controller.compiled=on
        from himpc_cli.control.compiled import CompileError

        if not isinstance(exc, CompileError):
            raise
        raise UserError(f"controller.compiled: {exc}") from None


def check_workspace(path: ReferencePath, robot: RobotModel, step: float) -> np.ndarray:
    """Approximate-model IK of P_d(τ) every ``step`` s of path time (and at τ = T and the
    path's ``key_times``: corners, waypoints), from home; returns θ at τ = 0 (n,) [rad].
    ``UserError`` naming the first unreachable point: the run would only hold the robot
    back (s → 0) or leave the workspace.

    ``step = 0`` checks only the first point (needed for the approach)."""
    times = [0.0] if step <= 0.0 else [*np.arange(0.0, path.duration, step), path.duration]
    if step > 0.0 and path.key_times.size:  # corners and waypoints of a polygon/waypoints path
        times = sorted({*times, *path.key_times.tolist()})
    targets = path.position(np.asarray(times))
    ik = PostureIK(robot.approx, robot.position_bounds, active_motors=robot.cfg.active_motors)
    theta = np.zeros(robot.n_motors)
    first = None
    for i, (tau, target) in enumerate(zip(times, targets, strict=True)):
        try:
            theta, _ = ik.solve(target, theta, from_far=i == 0)
        except UnreachableTargetError as exc:
            mm = ", ".join(f"{v * 1e3:.1f}" for v in target)
            raise UserError(
                f"path: the point at τ = {tau:.2f} s, ({mm}) mm, is outside the "
                f"workspace of the approximate model within the motor bounds "
                f"({exc}); nothing was run"
            ) from None
        first = theta if first is None else first
    assert first is not None
    return first


def home_posture(
    path: ReferencePath, robot: RobotModel, models: ControlModels, mode: str
) -> np.ndarray:
    """The posture θ_home (n,) [rad] a path started from home begins at.

    ``zero``: θ = 0. ``data``: the straight tool rolled about its shaft, a pure
    self-motion there (the motors whose tip-Jacobian column at θ = 0 is zero: the roll),
    so that the bend the kinematic data lean on most (the motor of largest
    |mean| / bound in the data, e.g. the pitch on the default data), moved from straight in
    its data sign, moves the approximate model's tip towards P_d(0) (azimuth about the
    shaft): from the singular straight posture the sign in which the bends leave zero
    sets the posture branch of the whole run, and this makes it the data's. Of the rolls
    on a 0.01 rad grid over the bounds that do, the one closest to 0; θ = 0 with a
    warning if there is none (or the group carries no input statistics). From θ = 0 a
    first target off the data's bend can lead into the mirror branch, where σ_P and the
    true error are large; rolling so that the data's whole mean bend (rather than its
    largest bend) points at P_d(0) turns the tool further and can do worse."""
    n = robot.n_motors
    zero = np.zeros(n)
    if mode == "zero":
        return zero
    mean = models.kin.input_mean
    fk, jac = robot.approx.casadi_functions
    free = np.linalg.norm(np.asarray(jac(zero)), axis=0) <= 1e-12
    if mean is None or not np.any(free) or np.all(free):
        return zero
    mean = np.asarray(mean, float)
    bound = robot.position_bounds
    lean = np.where(free, -np.inf, np.abs(mean) / bound)
    dominant = int(np.argmax(lean))
    roll = int(np.flatnonzero(free)[0])
    home_tip = np.asarray(fk(zero)).ravel()
    goal = path.position(0.0) - home_tip
    grid = np.arange(-bound[roll], bound[roll], 0.01)
    postures = np.zeros((grid.size, n))
    postures[:, roll] = grid
    postures[:, dominant] = 0.01 * np.sign(mean[dominant])
    moves = robot.approx.tip_positions(postures) - home_tip
    miss = np.angle(
        np.exp(1j * (np.arctan2(moves[:, 1], moves[:, 0]) - np.arctan2(goal[1], goal[0])))
    )
    hits = np.flatnonzero(
        (np.sign(miss[:-1]) != np.sign(miss[1:])) & (np.abs(miss[:-1]) < 0.5)
    )  # zero crossings, not the ±π wrap
    if hits.size == 0 or not np.any(goal[:2]):
        print(
            "warning: no roll of the straight tool points the data's bend at the path's "
            "first point; starting at θ = 0",
            file=sys.stderr,
        )
        return zero
    out = zero.copy()
    out[roll] = grid[min(hits, key=lambda i: abs(grid[i]))]
    return out


def start_posture(
    path: ReferencePath,
    robot: RobotModel,
    models: ControlModels,
    theta_guess: np.ndarray,
    settings: TrackSettings,
) -> tuple[np.ndarray, float]:
    """The posture θ_start (n,) [rad] an ``on_path`` run starts tracking from, and its
    residual |P̃(θ_start) − P_d(0)| [m].

    The BNN-corrected tip P̃ = P_app + P_err is put on P_d(0) with a posture of the family
    the training data was collected in (posture-optimal IK of the approximate model,
    ``PostureIK``), by correcting the IK target t: solve F(t) = P̃(IK_app(t)) − P_d(0) = 0
    from t = P_d(0), warm-started from ``theta_guess`` (the approximate IK of P_d(0)).
    Newton steps t ← t − J_F⁻¹ F with J_F by forward differences (3 more IK solves; the
    plain fixed point t ← t − F converges too, but only linearly, at a rate of 0.2-0.7 on
    the paper's circle), until |F| ≤ ``settings.start_tolerance``; each step moves the
    target by at most 5 mm and is halved while the corrected target is out of reach or the
    miss grows. If it does not converge in ``settings.start_iterations`` steps (a model
    far from its data can put P̃ out of reach), the closest posture found is returned with
    a warning on stderr (its residual is logged with the run). ``UserError`` only if
    P_d(0) itself is out of reach."""
    goal = path.position(0.0)
    ik = PostureIK(robot.approx, robot.position_bounds, active_motors=robot.cfg.active_motors)
    step = 1e-6  # forward-difference step of the target [m], 1000x the IK tolerance
    max_move = 5e-3  # largest change of the IK target per Newton step [m]

    def residual_at(target: np.ndarray, start: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
        try:
            theta, _ = ik.solve(target, start)
        except UnreachableTargetError:
            return None
        return theta, models.tip_numeric(theta)[0] - goal

    first = residual_at(goal, np.asarray(theta_guess, float))
    if first is None:
        mm = ", ".join(f"{v * 1e3:.2f}" for v in goal)
        raise UserError(
            f"path: start posture: the first point ({mm}) mm is out of reach of "
            "the approximate model; nothing was run"
        )
    target = goal.copy()
    theta, error = first
    best = (theta, error)
    for _ in range(settings.start_iterations):
        if np.linalg.norm(error) <= settings.start_tolerance:
            return theta, float(np.linalg.norm(error))
        columns = [residual_at(target + step * e, theta) for e in np.eye(3)]
        try:
            if any(c is None for c in columns):
                raise np.linalg.LinAlgError
            jac = np.column_stack([(c[1] - error) / step for c in columns])
            move = -np.linalg.solve(jac, error)
        except np.linalg.LinAlgError:
            move = -error
        move *= min(1.0, max_move / max(float(np.linalg.norm(move)), 1e-300))
        # backtrack while the corrected target is out of reach or the miss grows
        for _ in range(6):
            trial = residual_at(target + move, theta)
            if trial is not None and np.linalg.norm(trial[1]) < np.linalg.norm(error):
                break
            move *= 0.5
        else:
            break
        target = target + move
        theta, error = trial
        if np.linalg.norm(error) < np.linalg.norm(best[1]):
            best = (theta, error)
    theta, error = best
    miss = float(np.linalg.norm(error))
    if miss > settings.start_tolerance:
        print(
            f"warning: start posture: the BNN-corrected tip stays {miss * 1e3:.3g} mm from "
            f"the first point (run.start_tolerance {settings.start_tolerance * 1e3:g} mm); "
            "tracking starts from the closest posture found",
            file=sys.stderr,
        )
    return theta, miss
