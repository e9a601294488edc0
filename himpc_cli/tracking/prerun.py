"""Checks of a path made before a tracking run, beyond reach (``reach.py``): whether the
motors stay off their position bounds along it, and how well the model's data cover it.

Both only warn (or, with ``run.motor_limit_strict``, stop the stage before the run) and
record what they found in the run's metrics; neither changes what the run does.
"""

from __future__ import annotations

import sys
from typing import Any

import numpy as np

from himpc_cli.collection.cover import path_coverage
from himpc_cli.control.models import ControlModels
from himpc_cli.control.paths import ReferencePath
from himpc_cli.errors import UserError
from himpc_cli.robot.model import RobotModel
from himpc_cli.store import ArtifactStore
from himpc_cli.tracking.config import TrackSettings
from himpc_cli.tracking.reach import roll_along

AXES = ("x", "y", "z")


def motor_limit_check(
    path: ReferencePath, robot: RobotModel, theta_start: np.ndarray, settings: TrackSettings
) -> dict[str, float | None]:
    """The roll a path needs from ``theta_start`` (n,) [rad] if the tool follows its
    circling about the shaft by rolling (``roll_along``): a warning naming the path time
    where it reaches ``run.motor_limit_share`` of its bound (a one-line ``UserError``
    with ``run.motor_limit_strict``), and the metrics ``roll_needed_share_max`` [-] and
    ``roll_needed_near_bound_s`` [s] (None: never). Empty when the share is 0 or the
    robot's roll is not an active motor."""
    share = float(settings.motor_limit_share)
    report = roll_along(path, robot, theta_start) if share > 0.0 else None
    if report is None:
        return {}
    near = report.first_near_bound(share)
    metrics: dict[str, float | None] = {
        "roll_needed_share_max": report.share_max(),
        "roll_needed_near_bound_s": near,
    }
    if near is not None:
        message = (
            f"path: from τ = {near:.1f} s the roll motor would pass {share:.0%} of its "
            f"±{report.bound:g} rad bound if the tool followed the path's turns about "
            f"the shaft by rolling (up to {report.share_max():.0%}); the controllers "
            "must bend instead (controller.secondary.weights.position_bound)"
        )
        if settings.motor_limit_strict:
            raise UserError(f"{message}; nothing was run (run.motor_limit_strict)")
        print(f"warning: {message}", file=sys.stderr)
    return metrics


def data_coverage(
    store: ArtifactStore, dataset_id: str, path: ReferencePath, robot: RobotModel
) -> dict[str, Any]:
    """How well the model's dataset covers the path: the mean and max distance [mm] from
    the reference to the nearest tip of the data (the true tip where the data have it,
    else the measured one; for a home-start path also the way from home), printed, and
    the metrics ``coverage_mean_mm``, ``coverage_max_mm`` and ``coverage_dataset``."""
    frame, _ = store.load_dataset(dataset_id)
    for prefix in ("p_true", "p"):
        columns = [f"{prefix}_{a}" for a in AXES]
        if all(c in frame.columns for c in columns):
            break
    else:
        return {}
    home_tip = np.asarray(robot.approx.tip_positions(np.zeros(robot.n_motors))).ravel()
    entry = path_coverage(frame[columns].to_numpy(), home_tip, {"path": path.cfg})["path"]
    print(
        f"path: reference to the nearest tip of the model's data ({dataset_id}): mean "
        f"{entry['mean_mm']:.2f} mm, max {entry['max_mm']:.2f} mm"
    )
    return {
        "coverage_mean_mm": entry["mean_mm"],
        "coverage_max_mm": entry["max_mm"],
        "coverage_dataset": dataset_id,
        **{f"coverage_{k}": v for k, v in entry.items() if k.startswith("from_home")},
    }


BRANCH_CANDIDATES = 200
"""Data postures nearest P_d(0) a home-started run's positioning chooses from [-]."""


def _roll_feasible(
    path: ReferencePath, robot: RobotModel, candidates: np.ndarray, settings: TrackSettings
) -> np.ndarray:
    """The first of ``candidates`` (K, n) [rad] (nearest first) from which the path's
    turns about the shaft, followed by rolling (``roll_along``), keep the roll within
    ``run.motor_limit_share`` of its bound; failing that, the first one shifted by whole
    shaft turns of the roll that does (the tip is the same, the roll leaves the data by
    the shift); failing that, the nearest."""
    share = float(settings.motor_limit_share) or 1.0
    first = roll_along(path, robot, candidates[0])
    if first is None:
        return candidates[0]
    for shift in (0, 1, -1, 2, -2):
        for theta in candidates:
            moved = theta.copy()
            moved[first.motor] += shift * first.period
            report = roll_along(path, robot, moved, n_points=400)
            if report is not None and report.first_near_bound(share) is None:
                return moved
    return candidates[0]


def branch_posture(
    store: ArtifactStore,
    dataset_id: str,
    path: ReferencePath,
    robot: RobotModel,
    models: ControlModels,
    settings: TrackSettings,
) -> np.ndarray | None:
    """The posture (n,) [rad] a home-started run is positioned at before tracking when
    ``run.home_branch`` is ``data``: in the posture family of the model's data at P_d(0).

    From the singular straight posture the controllers' first moves choose the posture
    branch for the whole run, and which branch a model's gradient there favours is a
    matter of its seed; this posture fixes it to the data's. It starts at the data's
    posture whose tip (true where recorded, else measured) is nearest P_d(0) and moves
    the learned tip P̃ onto P_d(0) by minimum-norm Gauss-Newton steps (each at most 5 % of
    every motor's bound, inside 98 % of the bounds), so it stays in that posture's family.
    Of the data postures nearest P_d(0) it takes the nearest from which the path's turns
    about the shaft keep the roll inside ``run.motor_limit_share`` of its bound
    (``_roll_feasible``).
    None if the data have no motor or tip columns; the closest posture found if P̃ cannot
    be put within ``settings.start_tolerance`` in ``settings.start_iterations`` steps."""
    frame, _ = store.load_dataset(dataset_id)
    motors = [f"theta_{i}" for i in range(robot.n_motors)]
    if not all(c in frame.columns for c in motors):
        return None
    for prefix in ("p_true", "p"):
        columns = [f"{prefix}_{a}" for a in AXES]
        if all(c in frame.columns for c in columns):
            break
    else:
        return None
    return posture_in_data_family(
        frame[motors].to_numpy(float), frame[columns].to_numpy(float), path, robot, models, settings
    )


def posture_in_data_family(
    postures: np.ndarray,
    tips: np.ndarray,
    path: ReferencePath,
    robot: RobotModel,
    models: ControlModels,
    settings: TrackSettings,
) -> np.ndarray:
    """``branch_posture`` from the data's postures (M, n) [rad] and tips (M, 3) [m]."""
    goal = path.position(0.0)
    distance = np.linalg.norm(np.asarray(tips, float) - goal, axis=1)
    candidates = np.asarray(postures, float)[np.argsort(distance)[:BRANCH_CANDIDATES]]
    theta = _roll_feasible(path, robot, candidates, settings)
    bound = 0.98 * np.asarray(robot.position_bounds, float)
    jacobian = models.tip_jacobian_map(1)
    best, best_miss = theta.copy(), np.inf
    for _ in range(max(1, int(settings.start_iterations))):
        tip, jac = jacobian(theta)
        miss = goal - np.asarray(tip, float).ravel()
        if np.linalg.norm(miss) < best_miss:
            best, best_miss = theta.copy(), float(np.linalg.norm(miss))
        if best_miss <= settings.start_tolerance:
            break
        step = np.linalg.pinv(np.asarray(jac, float).reshape(3, -1)) @ miss
        step *= min(1.0, float(np.min(0.05 * bound / np.maximum(np.abs(step), 1e-300))))
        theta = np.clip(theta + step, -bound, bound)
    return best
