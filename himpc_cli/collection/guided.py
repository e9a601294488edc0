"""Uncertainty-guided excitation: where a run's σ_P was high, and the motor commands that
excite the robot around those postures (stage ``himpc guide``, ``stages/guide.py``).

Centres
    From the tracking steps of a stored run (its error window), the share ``guide.share``
    of steps with the largest ‖σ_P(θ)‖ (the kinematic BNN's predictive std at the measured
    θ, logged per step) are the candidates; ``guide.centres`` of them are picked greedily
    by ‖σ_P‖, each at least half the even spacing (in steps) from the others, so the
    centres spread over the run instead of piling up in one stretch.

Excitation around a centre θ_c
    In scaled motor coordinates u = θ / σ (σ: per-motor standard deviation of the parent
    dataset's postures), k samples at pass fractions s_j = (j + ½) / k:

    * self-motion: δu along the null space of the approximate tip Jacobian at θ_c
      (``collection/cover.py``'s ``SelfMotion``: sine periods ``guide.periods``, peak
      ``guide.amplitude``, sin² ramps), projected back so that the approximate tip stays at
      P_app(θ_c): the posture moves where σ_P was high, the tip does not;
    * perturbation: A w(s) sin(2π f s) d along one unit direction d of u drawn from the
      seed (the last period of ``guide.periods``), which moves the tip around P_app(θ_c).

    A perturbed posture is scaled back towards its self-motion posture where it would
    leave ``BOUND_SHARE`` of a position bound.

Unrecorded quintic moves (``approach_commands``) join home and the centres. Every command
is checked against the position and velocity bounds (``cover._check``) and, for the
hardware backend, against the torque bounds tightened as the controllers tighten them
(3σ_τ of the dynamic BNN, capped at κ τ_M: ``check_torques``; from the first centre on)
before anything moves.
SI units: m, rad, s, N·m.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from himpc_cli.collection.circles import Segment
from himpc_cli.collection.cover import (
    BOUND_SHARE,
    SETTLE_STEPS_TIME,
    SelfMotion,
    _check,
    sin2_window,
)
from himpc_cli.config.collection import CoverCollectionConfig
from himpc_cli.config.guide import GuideConfig
from himpc_cli.control.models import ControlModels
from himpc_cli.control.paths import approach_commands
from himpc_cli.errors import UserError
from himpc_cli.robot.ik import UnreachableTargetError
from himpc_cli.robot.model import RobotModel

RAMP = 0.25
"""Share of each centre's samples over which the excitation ramps in and out [-]."""


@dataclass(frozen=True)
class Centres:
    """The run steps chosen as excitation centres, in time order."""

    steps: np.ndarray
    """Indices into the run's tracking steps (m,)."""
    t: np.ndarray
    """Control time of each centre [s] (m,)."""
    theta: np.ndarray
    """Measured motor positions at the centres [rad] (m, n)."""
    sigma: np.ndarray
    """‖σ_P‖ at the centres [m] (m,)."""
    threshold: float
    """Smallest ‖σ_P‖ of the selected share of steps [m]."""


def pick_centres(
    t: np.ndarray, theta: np.ndarray, sigma: np.ndarray, share: float, count: int
) -> Centres:
    """The centres of one run: t (K,) [s], θ (K, n) [rad] and σ_P (K, 3) [m] per tracking
    step. Among the ``share`` of usable steps with the largest ‖σ_P‖, greedily by ‖σ_P‖,
    a step becomes a centre when it is at least K_u / (2 ``count``) steps (half the even
    spacing; K_u the usable steps) from every centre so far; if fewer than ``count`` are
    found so, the steps of the share farthest from the centres fill up (one by one, the
    highest ‖σ_P‖ first among equally far ones). Returned in time order.
    UserError if the run has fewer usable steps than ``count``."""
    norm = np.linalg.norm(sigma, axis=1)
    usable = np.flatnonzero(np.isfinite(norm) & np.all(np.isfinite(theta), axis=1))
    if len(usable) < count:
        raise UserError(
            f"guide.centres: the run has {len(usable)} usable tracking steps, fewer than "
            f"{count} centres"
        )
    n_top = max(count, int(np.ceil(share * len(usable))))
    order = usable[np.argsort(-norm[usable], kind="stable")[:n_top]]
    gap = max(1, len(usable) // (2 * count))
    chosen: list[int] = []
    for step in order:
        if len(chosen) < count and all(abs(int(step) - c) >= gap for c in chosen):
            chosen.append(int(step))
    rest = [int(s) for s in order if int(s) not in chosen]
    while len(chosen) < count:  # fill up: the step farthest from the centres (σ breaks ties)
        far = max(rest, key=lambda s: min(abs(s - c) for c in chosen))
        chosen.append(far)
        rest.remove(far)
    steps = np.sort(np.asarray(chosen))
    return Centres(steps, t[steps], theta[steps], norm[steps], float(norm[order].min()))


def _split(total: int, parts: int) -> list[int]:
    base, extra = divmod(total, parts)
    return [base + (1 if k < extra else 0) for k in range(parts)]


def _self_motion(robot: RobotModel, sigma: np.ndarray, cfg: GuideConfig) -> SelfMotion:
    """cover's ``SelfMotion`` with the guide's amplitude, periods and ramp."""
    dim = robot.n_motors - 3
    periods = list(cfg.periods) + [cfg.periods[-1]] * max(0, dim - len(cfg.periods))
    excitation = CoverCollectionConfig(
        excitation_passes=1,
        excitation_amplitude=cfg.amplitude,
        excitation_periods=periods[: max(dim, 1)],
        excitation_ramp=RAMP,
    )
    return SelfMotion(robot, sigma, excitation)


def excite(
    robot: RobotModel,
    theta_c: np.ndarray,
    n_samples: int,
    sigma: np.ndarray,
    cfg: GuideConfig,
    direction: np.ndarray,
) -> np.ndarray:
    """Postures [rad] (n_samples, n) around the centre θ_c (n,): the self-motion (tip held
    at P_app(θ_c)) plus the perturbation along ``direction`` (n,) of u = θ/σ (module
    docstring); within ``BOUND_SHARE`` of the position bounds."""
    s = (np.arange(n_samples) + 0.5) / n_samples
    nominal = np.repeat(np.asarray(theta_c, float)[None, :], n_samples, axis=0)
    postures = nominal.copy()
    if robot.n_motors > 3:
        motion = _self_motion(robot, sigma, cfg)
        target = np.asarray(motion.fk(theta_c)).ravel()
        delta = motion.offsets(nominal, 0)
        try:
            postures = np.array(
                [motion.project(q + d, target) for q, d in zip(nominal, delta, strict=True)]
            )
        except UnreachableTargetError as exc:
            message = str(exc).replace("collection.excitation_amplitude", "guide.amplitude")
            raise UserError(f"guide: {message}") from None
    unit = np.asarray(direction, float) / np.linalg.norm(direction)
    wave = cfg.amplitude * sin2_window(s, RAMP) * np.sin(2.0 * np.pi * cfg.periods[-1] * s)
    push = sigma[None, :] * wave[:, None] * unit[None, :]
    limit = BOUND_SHARE * robot.position_bounds
    for j, (q, d) in enumerate(zip(postures, push, strict=True)):
        room = (limit - np.sign(d) * q) / np.maximum(np.abs(d), 1e-300)
        postures[j] = q + d * float(np.clip(np.min(room), 0.0, 1.0))
    return postures


@dataclass
class GuidedPlan:
    """Segments and motor commands of one round's excitation run."""

    segments: list[Segment]
    """Unrecorded moves and recorded excitations, in running order."""
    plans: list[np.ndarray]
    """Motor commands [rad], one array (N_seg, n) per segment."""
    counts: list[int]
    """Recorded samples per centre."""


def plan_guided(
    robot: RobotModel,
    centres: Centres,
    sigma: np.ndarray,
    cfg: GuideConfig,
    first_trajectory: int,
    seed: int,
    round_index: int,
) -> GuidedPlan:
    """The commands exciting every centre in turn (``excite``), joined by unrecorded
    quintic moves from home and between the centres, each held ``SETTLE_STEPS_TIME``;
    excitation i is recorded as trajectory ``first_trajectory + i``. Every command is
    checked against the position and velocity bounds (UserError naming the segment);
    nothing moves. The perturbation directions are drawn from ``seed`` and
    ``round_index``."""
    period = cfg.sample_period
    rng = np.random.default_rng([seed, round_index, 0x6E1DE])
    segments: list[Segment] = []
    plans: list[np.ndarray] = []
    counts = _split(cfg.samples_per_round, len(centres.steps))
    if min(counts) < 2:
        raise UserError(
            f"guide.samples_per_round: {cfg.samples_per_round} samples leave {min(counts)} "
            f"for a centre of {len(counts)}; too few"
        )
    theta = np.zeros(robot.n_motors)
    hold = int(round(SETTLE_STEPS_TIME / period))
    for i, (theta_c, count) in enumerate(zip(centres.theta, counts, strict=True)):
        postures = excite(robot, theta_c, count, sigma, cfg, rng.normal(size=robot.n_motors))
        name = f"guide centre {i} (τ = {centres.t[i]:.1f} s)"
        move = approach_commands(
            theta, postures[0], period, robot.velocity_bounds, cfg.transition_speed
        )
        move = np.vstack([move, np.repeat(move[-1:], hold, axis=0)])
        _check(f"move to {name}", move, theta, robot, period)
        segments.append(Segment(f"move to {name}", np.full((len(move), 3), np.nan), False, -1))
        plans.append(move)
        _check(name, postures, move[-1], robot, period)
        segments.append(Segment(name, np.full((count, 3), np.nan), True, first_trajectory + i))
        plans.append(postures)
        theta = postures[-1]
    return GuidedPlan(segments, plans, counts)


def check_torques(
    models: ControlModels,
    plan: GuidedPlan,
    period: float,
    sigma_factor: float,
    cap: float | None,
) -> float:
    """The largest (|Γ̃(θ, θ̇)| + t) / τ_M over every planned command, t = min(c σ_τ(θ, θ̇),
    κ τ_M) the controllers' torque tightening (c = ``sigma_factor``, κ = ``cap``, None:
    uncapped), θ̇ by backward differences at the command ``period`` [s] [-]; UserError
    naming the segment, step and motor where it exceeds 1 (the dynamic BNN predicts a
    torque beyond the tightened bound). The first segment, the way from home to the first
    centre, is the approach every stage drives (``collect``, ``track``) and is not
    checked: the straight home posture lies outside the data, where the dynamic BNN's
    torque is unknown (the check starts where it ends, at the first centre)."""
    worst = 0.0
    previous = plan.plans[0][-1]
    bounds = models.bounds.torque
    for segment, commands in zip(plan.segments[1:], plan.plans[1:], strict=True):
        rates = np.diff(np.vstack([previous, commands]), axis=0) / period
        for k, (theta, rate) in enumerate(zip(commands, rates, strict=True)):
            tau, std = models.torque_numeric(theta, rate)
            tightening = (
                sigma_factor * std if cap is None else np.minimum(sigma_factor * std, cap * bounds)
            )
            ratio = (np.abs(tau) + tightening) / bounds
            i = int(np.argmax(ratio))
            if ratio[i] > 1.0:
                raise UserError(
                    f"guide: {segment.name}, step {k}: motor {i} needs |Γ̃| + "
                    f"min({sigma_factor:g}σ_τ, κτ_M) = {ratio[i] * bounds[i]:.2f} N·m beyond "
                    f"±{bounds[i]:g} N·m; lower guide.amplitude or "
                    "guide.transition_speed, or raise guide.sample_period"
                )
            worst = max(worst, float(ratio[i]))
        previous = commands[-1]
    return worst
