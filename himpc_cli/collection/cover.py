"""A collection that covers the tracking task: the reference paths with corrected
commands and self-motion excitation (option ``collection=cover``,
``CoverCollectionConfig``).

Passes
    For every covered path (any option of the ``path`` config group, the user's own
    included: ``config/path_group.py``) the reference points R follow
    the path's shape, spaced half by arc length and half by the posture change of the
    approximate IK (so a pass slows down where the posture turns fast). Each path is run
    once on the posture-optimal IK postures (coverage pass, solved from home like the
    tracking stage's workspace check and approach, so the data sit on that branch) and
    ``excitation_passes`` times with the posture moved along the self-motions (each
    continuing from the previous pass's end, backwards, forwards, ...). A path started
    from home has its way from home recorded before its coverage pass: a quintic in motor
    space from θ = 0 to the pass's first posture (``home_share`` of the pass's samples);
    not a tip-space line, because near the singular straight posture the posture-optimal
    IK turns the roll faster than the velocity bounds allow. Between passes, and across
    IK branch jumps inside a pass (a step beyond ``JUMP_SPEED`` of the velocity bounds),
    the motors move in motor space with a quintic law, unrecorded.

Correction (pilot passes)
    The approximate model's IK places the APPROXIMATE tip on R; the true tip lands
    elsewhere. A pilot pass runs the planned commands on the backend and measures the tip
    M of every sample; each command is then corrected by one Newton step on the measured
    miss with the approximate Jacobian, θ ← θ − J_app(θ)⁺ (M − R) (iterative learning
    control in motor space; a corrected TIP target would often lie outside the
    approximate model's workspace). Only the backend's measured tip is used (a lab has no
    true kinematic model). A sample whose miss grew falls back to its best posture with
    half the step; an accepted step rescales the next by the share of the miss it removed
    (``PilotCorrection``).

Self-motion excitation
    In scaled motor coordinates u = θ / σ (σ: per-motor standard deviation of the coverage
    postures), N(θ) is an orthonormal basis of the null space of the approximate model's
    tip Jacobian J_app(θ) diag(σ), carried from point to point by projection (no sign
    flips between neighbours). The excitation is
        δu_k = A w(s_k) [sin(2π f_1 s_k + φ), sin(2π f_2 s_k + φ)] along N(θ*_k),
    s_k ∈ (0, 1) the pass fraction, w a sin² ramp at both ends, A = ``excitation_amplitude``
    and f = ``excitation_periods``, φ = 2π k / (passes) for the k-th pass. θ*_k + σ δu_k is
    then projected back onto P_app(θ) = R_k by Gauss-Newton minimum-norm steps, so the
    approximate tip stays on the reference while the posture moves along the
    self-motion; δθ is scaled down where θ* + δθ would leave ``BOUND_SHARE`` of a bound.

SI units: m, rad, s. Nothing here moves the robot: ``plan_cover`` checks every command
against the position and velocity bounds before the caller runs it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from himpc_cli.collection.circles import Segment, quintic
from himpc_cli.config.collection import CoverCollectionConfig
from himpc_cli.control.config import PathConfig
from himpc_cli.control.paths import ReferencePath, approach_commands
from himpc_cli.errors import UserError
from himpc_cli.robot.ik import IKSettings, PostureIK, UnreachableTargetError
from himpc_cli.robot.model import RobotModel

SETTLE_STEPS_TIME = 0.5
"""Hold after each unrecorded move between passes [s]."""
BOUND_SHARE = 0.9
"""The excitation is scaled down where θ* + δθ would leave this share of ±θ_M [-]."""
CORRECTION_DAMPING = 1e-4
"""Damping λ of the pilot correction J⁺ = Jᵀ(JJᵀ + λ²I)⁻¹ [m/rad]."""
CORRECTION_STEP = 0.25
"""Largest pilot correction per sample, as a share of each motor's bound [-]."""
JUMP_SPEED = 0.5
"""A recorded step faster than this share of the velocity bounds counts as an IK branch
jump and is bridged by an unrecorded move [-] (keeps the recorded motion moderate)."""
PROJECTION_TOLERANCE = 1e-9
"""Tip residual of an excited posture accepted as on the target [m]."""


@dataclass(frozen=True)
class Pass:
    """One recorded pass along the reference points of a path."""

    name: str
    """Human-readable name (progress and error messages)."""
    path: str
    """Name of the covered path (its ``path`` config option)."""
    references: np.ndarray
    """Reference points R the TRUE tip should follow [m], shape (N, 3)."""
    excitation: int
    """-1 for the coverage pass, else the index k of the excitation pass."""
    trajectory: int
    """Value of the dataset's ``trajectory`` column for this pass."""
    from_home: int = 0
    """Recorded samples of the way from home before the pass (quintic in motor space from
    θ = 0 to the pass's first posture); 0 for none."""


def resample_by_length(points: np.ndarray, n: int) -> np.ndarray:
    """``n`` points [m] (n, 3) uniformly spaced in arc length along the polyline
    ``points`` (M, 3), both ends included."""
    steps = np.linalg.norm(np.diff(points, axis=0), axis=1)
    arc = np.concatenate([[0.0], np.cumsum(steps)])
    where = np.linspace(0.0, arc[-1], n)
    return np.column_stack([np.interp(where, arc, points[:, i]) for i in range(3)])


def path_shape(path_cfg: PathConfig, n_fine: int = 2001) -> np.ndarray:
    """The geometric shape of a path: P_d(τ) on a fine τ grid [m] (n_fine, 3)."""
    path = ReferencePath(path_cfg)
    return path.position(np.linspace(0.0, path.duration, n_fine))


def way_from_home(
    path_cfg: PathConfig, home_tip: np.ndarray, n_fine: int = 400
) -> np.ndarray | None:
    """The straight way from the home tip (3,) [m] to the first point of a home-start
    path [m] (n_fine, 3) (used to measure coverage); None for a path started on it."""
    if path_cfg.start != "home":
        return None
    first = path_shape(path_cfg, 2)[0]
    return home_tip + np.linspace(0.0, 1.0, n_fine)[:, None] * (first - home_tip)


def budget(cfg: CoverCollectionConfig) -> tuple[list[int], list[int]]:
    """Recorded samples per path of the coverage passes and of each excitation pass."""
    n_paths = len(cfg.paths)
    n_cover = (
        int(round(cfg.coverage_share * cfg.n_samples)) if cfg.excitation_passes else (cfg.n_samples)
    )
    n_excite = cfg.n_samples - n_cover

    def split(total: int, parts: int) -> list[int]:
        base, extra = divmod(total, parts)
        return [base + (1 if k < extra else 0) for k in range(parts)]

    per_path_cover = split(n_cover, n_paths)
    per_pass_excite = (
        split(n_excite, n_paths * cfg.excitation_passes) if (cfg.excitation_passes) else []
    )
    return per_path_cover, per_pass_excite


def retimed_references(shape: np.ndarray, n: int, robot: RobotModel, ik: PostureIK) -> np.ndarray:
    """``n`` reference points [m] (n, 3) along ``shape``, spaced half by arc length and
    half by the posture change of the uncorrected posture-optimal IK (largest motor step
    over its velocity bound), so a pass slows down where the posture turns fast (e.g.
    the roll near a near-singular posture)."""
    fine = resample_by_length(shape, min(1000, max(200, 4 * n)))
    try:
        theta = ik.solve_path(fine, np.zeros(robot.n_motors), far_start=True)
    except UnreachableTargetError as exc:
        raise UserError(
            f"collection: path point unreachable by the approximate model "
            f"within the motor bounds: {exc}"
        ) from None
    length_steps = np.linalg.norm(np.diff(fine, axis=0), axis=1)
    posture_steps = np.max(np.abs(np.diff(theta, axis=0)) / robot.velocity_bounds, axis=1)
    weight = 0.5 * length_steps / length_steps.sum() + 0.5 * posture_steps / max(
        posture_steps.sum(), 1e-300
    )
    where = np.concatenate([[0.0], np.cumsum(weight)])
    grid = np.linspace(0.0, where[-1], n)
    return np.column_stack([np.interp(grid, where, fine[:, i]) for i in range(3)])


def cover_passes(
    cfg: CoverCollectionConfig,
    paths: dict[str, PathConfig],
    robot: RobotModel,
    ik_settings: IKSettings,
) -> list[Pass]:
    """The recorded passes in the order they run: per path of ``cfg.paths`` (its config
    in ``paths``, by name), the coverage pass (for a home-start path preceded by its way
    from home), then its excitation passes, which run the path backwards, forwards, ...
    (each starts where the previous ended). ``trajectory`` numbers them 0, 1, ... in that
    order."""
    per_path_cover, per_pass_excite = budget(cfg)
    ik = PostureIK(robot.approx, robot.position_bounds, ik_settings, robot.cfg.active_motors)
    passes: list[Pass] = []
    for p, name in enumerate(cfg.paths):
        from_home = paths[name].start == "home"
        shape = path_shape(paths[name])
        fine_plan: dict[int, np.ndarray] = {}
        counts = [per_path_cover[p]] + [
            per_pass_excite[p * cfg.excitation_passes + k] for k in range(cfg.excitation_passes)
        ]
        for k, count in enumerate(counts):
            n_home = 0
            if k == 0 and from_home:
                n_home = int(round(cfg.home_share * count))
            if count - n_home < 2 or (from_home and k == 0 and n_home < 2):
                raise UserError(
                    f"collection.n_samples: {cfg.n_samples} samples leave "
                    f"{count} for a pass of path {name}; too few"
                )
            label = "coverage" if k == 0 else f"self-motion {k}"
            if count - n_home not in fine_plan:
                fine_plan[count - n_home] = retimed_references(shape, count - n_home, robot, ik)
            refs = fine_plan[count - n_home]
            passes.append(
                Pass(
                    f"{name} {label}",
                    name,
                    refs if k % 2 == 0 else refs[::-1],
                    k - 1,
                    len(passes),
                    n_home,
                )
            )
    return passes


def sin2_window(s: np.ndarray, ramp: float) -> np.ndarray:
    """1 inside, sin² ramps over the first and last ``ramp`` share of s ∈ [0, 1]."""
    if ramp <= 0.0:
        return np.ones_like(s)
    edge = np.minimum(np.minimum(s, 1.0 - s) / ramp, 1.0)
    return np.sin(0.5 * np.pi * edge) ** 2


class SelfMotion:
    """Self-motion excitation of one pass (see the module docstring)."""

    def __init__(self, robot: RobotModel, sigma: np.ndarray, cfg: CoverCollectionConfig) -> None:
        self.fk, self.jac = robot.approx.casadi_functions
        self.limit = BOUND_SHARE * robot.position_bounds
        self.max_step = 0.05 * robot.position_bounds
        self.sigma = np.asarray(sigma, float)
        self.cfg = cfg
        self.dim = robot.n_motors - 3

    def offsets(self, nominal: np.ndarray, k: int) -> np.ndarray:
        """δθ [rad] (N, n) along the null space at the nominal postures (N, n), scaled
        down where θ* + δθ would leave ``BOUND_SHARE`` of the bounds."""
        cfg = self.cfg
        n_points = len(nominal)
        s = (np.arange(n_points) + 0.5) / n_points
        phase = 2.0 * np.pi * k / max(cfg.excitation_passes, 1)
        freqs = np.asarray(cfg.excitation_periods[: self.dim], float)
        coeff = (
            cfg.excitation_amplitude
            * sin2_window(s, cfg.excitation_ramp)[:, None]
            * (np.sin(2.0 * np.pi * freqs[None, :] * s[:, None] + phase))
        )
        out = np.empty_like(nominal)
        basis = None
        for i, theta in enumerate(nominal):
            jac_u = np.asarray(self.jac(theta)) * self.sigma[None, :]
            null = np.linalg.svd(jac_u)[2][3:].T
            if basis is None:
                basis = null
            else:  # carry the previous basis into the new null space (polar factor)
                u, _, vt = np.linalg.svd(null @ (null.T @ basis), full_matrices=False)
                basis = u @ vt
            delta = self.sigma * (basis @ coeff[i])
            room = (self.limit - np.sign(delta) * theta) / np.maximum(np.abs(delta), 1e-300)
            out[i] = delta * float(np.clip(np.min(room), 0.0, 1.0))
        return out

    def project(self, theta: np.ndarray, target: np.ndarray) -> np.ndarray:
        """θ moved back onto P_app(θ) = target by minimum-norm steps in u = θ/σ."""
        error = np.full(3, np.nan)
        for _ in range(60):
            error = target - np.asarray(self.fk(theta)).ravel()
            if not np.all(np.isfinite(error)):
                break
            if np.linalg.norm(error) < PROJECTION_TOLERANCE:
                return theta
            jac_u = np.asarray(self.jac(theta)) * self.sigma[None, :]
            step = self.sigma * np.linalg.lstsq(jac_u, error, rcond=None)[0]
            theta = theta + step / max(1.0, float(np.max(np.abs(step) / self.max_step)))
        raise UnreachableTargetError(
            "the self-motion posture could not be projected back onto "
            f"the target (residual {np.linalg.norm(error) * 1e3:.3g} "
            "mm); lower collection.excitation_amplitude"
        )


@dataclass
class CoverPlan:
    """Segments and motor commands of one backend run of the cover collection."""

    segments: list[Segment]
    """Unrecorded moves and recorded passes, in running order."""
    plans: list[np.ndarray]
    """Motor commands [rad], one array (N_seg, n) per segment."""
    sigma: np.ndarray
    """Per-motor standard deviation of the coverage postures [rad] (n,)."""
    excitation: np.ndarray
    """Largest |δθ| / σ per motor over the excitation passes [-] (n,) (0 without)."""
    on_reference: np.ndarray
    """Per recorded sample, in order: True on a pass (it has a reference point), False on
    a way from home."""


def _check(
    name: str, commands: np.ndarray, previous: np.ndarray, robot: RobotModel, period: float
) -> None:
    """Every command within ±θ_M and every step within ±θ̇_M (UserError otherwise)."""
    over = np.abs(commands) / robot.position_bounds
    if np.any(over > 1.0):
        k, i = np.unravel_index(np.argmax(over), over.shape)
        raise UserError(
            f"collection {name}: point {k} needs motor {i} at "
            f"{commands[k, i]:.1f} rad beyond ±{robot.position_bounds[i]:g} rad; "
            "lower collection.excitation_amplitude"
        )
    speeds = np.abs(np.diff(np.vstack([previous, commands]), axis=0)) / period
    if np.any(speeds > robot.velocity_bounds):
        k, i = np.unravel_index(np.argmax(speeds / robot.velocity_bounds), speeds.shape)
        raise UserError(
            f"collection {name}: point {k} needs motor {i} at {speeds[k, i]:.1f} "
            f"rad/s, beyond ±{robot.velocity_bounds[i]:g} rad/s; add samples, "
            "lengthen collection.sample_period or lower the excitation"
        )


def pass_postures(
    robot: RobotModel, cfg: CoverCollectionConfig, ik_settings: IKSettings, passes: list[Pass]
) -> tuple[list[np.ndarray], np.ndarray, np.ndarray]:
    """Uncorrected motor positions of every pass [rad] (N, n): the approximate IK of the
    reference points (coverage passes from home, excitation passes continuing from the
    previous pass) with the self-motion excitation added and projected back; also σ (n,)
    and the largest |δθ|/σ per motor (n,)."""
    if cfg.excitation_passes and robot.n_motors <= 3:
        raise UserError(
            f"collection.excitation_passes: a robot with {robot.n_motors} active "
            "motors has no self-motions; set it to 0"
        )
    ik = PostureIK(robot.approx, robot.position_bounds, ik_settings, robot.cfg.active_motors)
    nominal: list[np.ndarray] = []
    for p in passes:
        start = nominal[-1][-1] if p.excitation >= 0 else np.zeros(robot.n_motors)
        try:
            nominal.append(ik.solve_path(p.references, start, far_start=p.excitation < 0))
        except UnreachableTargetError as exc:
            raise UserError(
                f"collection {p.name}: target unreachable by the approximate "
                f"model within the motor bounds: {exc}"
            ) from None
    coverage = np.vstack([q for p, q in zip(passes, nominal, strict=True) if p.excitation < 0])
    sigma = np.maximum(coverage.std(axis=0), 1e-3 * robot.position_bounds)
    motion = SelfMotion(robot, sigma, cfg)
    excitation = np.zeros(robot.n_motors)
    out = []
    for p, plan in zip(passes, nominal, strict=True):
        if p.excitation >= 0:
            delta = motion.offsets(plan, p.excitation)
            excitation = np.maximum(excitation, np.max(np.abs(delta), axis=0) / sigma)
            try:
                plan = np.array(
                    [
                        motion.project(q + d, t)
                        for q, d, t in zip(plan, delta, p.references, strict=True)
                    ]
                )
            except UnreachableTargetError as exc:
                raise UserError(f"collection {p.name}: {exc}") from None
        out.append(plan)
    return out, sigma, excitation


class PilotCorrection:
    """The per-sample correction of the commands from the pilot passes.

    After each run, a sample whose measured miss e = M − R shrank keeps its new posture;
    one whose miss grew falls back to its best posture so far and halves its gain. The
    next posture is θ_best − g J_app(θ_best)⁺ e_best (damped by ``CORRECTION_DAMPING``,
    limited to ``CORRECTION_STEP`` of the bounds, clipped to them). The gain g starts at
    1 and, on an accepted step that removed a share r = (e_best,old − e)·e_best,old /
    |e_best,old|² of the miss, becomes g / r clipped to [0.25, 4] (a scalar secant
    update: the true robot answers the approximate Jacobian's steps weaker, r < 1, or
    stronger, r > 1, than predicted)."""

    def __init__(self, robot: RobotModel) -> None:
        self.robot = robot
        _, self.jac = robot.approx.casadi_functions
        self.best: np.ndarray | None = None
        self.best_miss: np.ndarray | None = None
        self.gain: np.ndarray | None = None
        self.rejected = 0
        """Samples whose last step was rejected."""

    def next_postures(
        self, postures: list[np.ndarray], misses: list[np.ndarray]
    ) -> list[np.ndarray]:
        """Postures of the next run (per pass, (N, n) [rad]) from those just run and their
        measured misses (per pass, (N, 3) [m])."""
        theta, miss = np.vstack(postures), np.vstack(misses)
        if self.best is None or self.best_miss is None or self.gain is None:
            self.best, self.best_miss, self.gain = theta, miss, np.ones(len(miss))
        else:
            old = self.best_miss
            accept = np.linalg.norm(miss, axis=1) < np.linalg.norm(old, axis=1)
            ratio = np.einsum("ij,ij->i", old - miss, old) / np.maximum(
                np.einsum("ij,ij->i", old, old), 1e-18
            )
            self.gain = np.where(
                accept, np.clip(self.gain / np.maximum(ratio, 1e-9), 0.25, 4.0), 0.5 * self.gain
            )
            self.best = np.where(accept[:, None], theta, self.best)
            self.best_miss = np.where(accept[:, None], miss, old)
            self.rejected = int((~accept).sum())
        limit = CORRECTION_STEP * self.robot.position_bounds
        bounds = self.robot.position_bounds
        out = np.empty_like(self.best)
        for i, (q, e, g) in enumerate(zip(self.best, self.best_miss, self.gain, strict=True)):
            j = np.asarray(self.jac(q))
            step = g * (j.T @ np.linalg.solve(j @ j.T + CORRECTION_DAMPING**2 * np.eye(3), e))
            step /= max(1.0, float(np.max(np.abs(step) / limit)))
            out[i] = np.clip(q - step, -bounds, bounds)
        return np.split(out, np.cumsum([len(p) for p in postures])[:-1])


def _chunks(
    plan: np.ndarray, start: np.ndarray, velocity_bounds: np.ndarray, period: float
) -> list[tuple[int, int]]:
    """Index ranges [lo, hi) of ``plan`` (N, n) between steps beyond ``JUMP_SPEED`` of
    the velocity bounds (IK branch jumps, bridged by unrecorded moves)."""
    speeds = np.abs(np.diff(np.vstack([start, plan]), axis=0)) / period
    fast = np.any(speeds > JUMP_SPEED * velocity_bounds, axis=1)
    jumps = [int(k) for k in np.flatnonzero(fast) if k > 0]
    edges = [0, *jumps, len(plan)]
    return list(zip(edges[:-1], edges[1:], strict=True))


def plan_cover(
    robot: RobotModel,
    cfg: CoverCollectionConfig,
    passes: list[Pass],
    postures: list[np.ndarray],
    sigma: np.ndarray,
    excitation: np.ndarray,
) -> CoverPlan:
    """The commands of one backend run from the pass postures (N, n) [rad]: unrecorded
    quintic moves between passes and across IK branch jumps, the recorded way from home
    of home-start paths; every command checked against the bounds (nothing moves)."""
    period = cfg.sample_period
    segments: list[Segment] = []
    plans: list[np.ndarray] = []
    mask: list[np.ndarray] = []
    theta = np.zeros(robot.n_motors)
    for p, plan in zip(passes, postures, strict=True):
        goal = np.zeros_like(theta) if p.from_home else plan[0]
        move = approach_commands(theta, goal, period, robot.velocity_bounds, cfg.transition_speed)
        hold = np.repeat(goal[None, :], int(round(SETTLE_STEPS_TIME / period)), axis=0)
        move = np.vstack([move, hold])
        _check(f"move to {p.name}", move, theta, robot, period)
        segments.append(Segment(f"move to {p.name}", np.full((len(move), 3), np.nan), False, -1))
        plans.append(move)
        if p.from_home:
            way = quintic(np.arange(1, p.from_home + 1) / p.from_home)[:, None] * plan[0]
            _check(f"{p.name}: way from home", way, goal, robot, period)
            segments.append(
                Segment(
                    f"{p.name}: way from home", np.full((len(way), 3), np.nan), True, p.trajectory
                )
            )
            plans.append(way)
            mask.append(np.zeros(len(way), bool))
            goal = way[-1]
        for part, (lo, hi) in enumerate(_chunks(plan, goal, robot.velocity_bounds, period)):
            if part:  # an IK branch jump between plan[lo - 1] and plan[lo]: bridge it
                bridge = approach_commands(
                    plan[lo - 1], plan[lo], period, robot.velocity_bounds, cfg.transition_speed
                )[:-1]
                if len(bridge):
                    _check(f"{p.name}: bridge {part}", bridge, plan[lo - 1], robot, period)
                    recorded = cfg.record_bridges
                    segments.append(
                        Segment(
                            f"{p.name}: bridge {part}",
                            np.full((len(bridge), 3), np.nan),
                            recorded,
                            p.trajectory if recorded else -1,
                        )
                    )
                    plans.append(bridge)
                    if recorded:
                        mask.append(np.zeros(len(bridge), bool))
            chunk = plan[lo:hi]
            previous = goal if lo == 0 else (plans[-1][-1] if part else plan[lo - 1])
            _check(p.name, chunk, previous, robot, period)
            segments.append(Segment(p.name, p.references[lo:hi], True, p.trajectory))
            plans.append(chunk)
            mask.append(np.ones(len(chunk), bool))
        theta = plan[-1]
    return CoverPlan(segments, plans, sigma, excitation, np.concatenate(mask))


def nearest_distances(points: np.ndarray, cloud: np.ndarray, chunk: int = 256) -> np.ndarray:
    """Distance [m] from each of ``points`` (M, 3) to its nearest neighbour in ``cloud``
    (K, 3), shape (M,)."""
    out = np.empty(len(points))
    for start in range(0, len(points), chunk):
        block = points[start : start + chunk]
        d2 = ((block[:, None, :] - cloud[None, :, :]) ** 2).sum(axis=2)
        out[start : start + chunk] = np.sqrt(d2.min(axis=1))
    return out


def path_coverage(
    tips: np.ndarray, home_tip: np.ndarray, paths: dict[str, PathConfig], n_points: int = 400
) -> dict[str, dict[str, float]]:
    """How well the tips (K, 3) [m] of a dataset cover each path of ``paths`` (by name):
    mean and max distance [mm] from ``n_points`` reference points of the path (uniform in
    arc length) to the nearest tip, and for home-start paths the same for the way from
    ``home_tip`` (3,) [m]."""
    out: dict[str, dict[str, float]] = {}
    for name, path_cfg in paths.items():
        points = resample_by_length(path_shape(path_cfg), n_points)
        dist = nearest_distances(points, tips) * 1e3
        entry = {"mean_mm": float(dist.mean()), "max_mm": float(dist.max())}
        home = way_from_home(path_cfg, np.asarray(home_tip, float))
        if home is not None:
            hd = nearest_distances(resample_by_length(home, n_points // 4), tips) * 1e3
            entry |= {"from_home_mean_mm": float(hd.mean()), "from_home_max_mm": float(hd.max())}
        out[name] = entry
    return out
