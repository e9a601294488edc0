"""The learned tip model P̃(θ) = P_app(θ) + BNN(θ) of a robot, evaluated at motor postures
that are not rows of a dataset (self-motion scans, closed-loop runs)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from himpc_cli.errors import UserError
from himpc_cli.evaluation.posteriors import predict_with
from himpc_cli.models.artifact import LearnedGroup
from himpc_cli.robot.model import RobotModel

AXES = ("x", "y", "z")


@dataclass
class TipPredictor:
    """P̃(θ) and its predictive variance for motor postures θ (N, n) [rad] -> (N, 3) [m, m²]."""

    group: LearnedGroup
    robot: RobotModel
    with_baseline: bool
    """Whether the group learnt the residual to the approximate model (P_app is added)."""

    def predict(self, thetas: np.ndarray, posterior: str) -> tuple[np.ndarray, np.ndarray]:
        """(mean (N, 3) [m], variance (N, 3) [m²]) under ``posterior``."""
        pred = predict_with(self.group.bnn, np.asarray(thetas, float), posterior)
        mean = pred.mean
        if self.with_baseline:
            mean = mean + self.robot.approx.tip_positions(thetas)
        return mean, pred.var


def tip_predictor(group: LearnedGroup, robot: RobotModel, what: str) -> TipPredictor:
    """The tip model of a kinematic ``group`` for ``robot``; UserError (naming ``what``, the
    option that needs it) if the group does not map the robot's motor positions to the
    tip (imported data with other columns)."""
    columns = group.columns
    motors = [f"theta_{i}" for i in range(robot.n_motors)]  # dataset columns: active motors
    targets = [f"p_{a}" for a in AXES]
    if columns.inputs != motors or columns.targets != targets:
        raise UserError(
            f"{what}: the kinematic group maps {columns.inputs} -> "
            f"{columns.targets}, not the robot's motor positions {motors} -> "
            f"{targets}"
        )
    if columns.baseline not in ([], [f"p_app_{a}" for a in AXES]):
        raise UserError(
            f"{what}: unknown baseline columns {columns.baseline} of the "
            "kinematic group (expected the approximate model p_app_x/y/z)"
        )
    return TipPredictor(group, robot, bool(columns.baseline))
