"""The robot as the rest of the pipeline sees it: motor space in, tip position out.

``RobotModel`` joins the tendon transmission with two DH chains of the same structure: the
true geometry (what the simulation builds) and the approximate model (true link lengths plus
``link_length_errors``, what the controller and the data collection use, paper IV-A).
"""

from __future__ import annotations

from functools import cached_property
from typing import Any

import casadi as ca
import numpy as np

from himpc_cli.robot.config import RobotConfig
from himpc_cli.robot.kinematics import SerialKinematics, dh_rows
from himpc_cli.robot.mathops import CASADI, NUMPY, MathOps
from himpc_cli.robot.transmission import Transmission


class MotorKinematics:
    """P(θ) = P_q(q(θ)) and its motor Jacobian ∂P/∂θ = (∂P_q/∂q) L(θ)."""

    def __init__(self, transmission: Transmission, chain: SerialKinematics) -> None:
        self.transmission = transmission
        self.chain = chain

    def tip_position(self, theta: Any, ops: MathOps = NUMPY) -> Any:
        """Tip position [m], shape (3, 1), from motor positions θ [rad], shape (n, 1)."""
        return self.chain.tip_position(self.transmission.joint_positions(theta, ops), ops)

    def joint_frames(self, theta: Any, ops: MathOps = NUMPY) -> tuple[list[Any], list[Any], Any]:
        """Rotations (3, 3) and origins (3, 1) of every joint frame in the base frame and the
        tip position (3, 1) [m] at motor positions θ (n, 1) (``SerialKinematics.joint_frames``
        at q(θ))."""
        return self.chain.joint_frames(self.transmission.joint_positions(theta, ops), ops)

    def jacobian(self, theta: Any, ops: MathOps = NUMPY) -> Any:
        """∂P/∂θ [m/rad], shape (3, n)."""
        q = self.transmission.joint_positions(theta, ops)
        return self.chain.joint_jacobian(q, ops) @ self.transmission.jacobian(theta, ops)

    @cached_property
    def casadi_functions(self) -> tuple[ca.Function, ca.Function]:
        """SX Functions ``P(theta) -> (3,1)`` and ``J(theta) -> (3,n)``, built from the same
        source as the numpy path; also the fast numeric evaluator."""
        theta = ca.SX.sym("theta", self.transmission.n_active)
        tip = self.tip_position(theta, CASADI)
        fk = ca.Function("tip_position", [theta], [tip], ["theta"], ["p"])
        jac = ca.Function("tip_jacobian", [theta], [self.jacobian(theta, CASADI)], ["theta"], ["J"])
        return fk, jac

    def tip_positions(self, thetas: np.ndarray) -> np.ndarray:
        """Batched tip positions [m], shape (N, 3), from θ of shape (N, n)."""
        fk, _ = self.casadi_functions
        thetas = np.atleast_2d(np.asarray(thetas, dtype=float))
        return np.asarray(fk.map(thetas.shape[0])(thetas.T)).T


class RobotModel:
    """Transmission plus true and approximate kinematics of one configured robot."""

    def __init__(self, cfg: RobotConfig) -> None:
        self.cfg = cfg
        self.transmission = Transmission(cfg)
        true_lengths = list(cfg.link_lengths)
        approx_lengths = [t + e for t, e in zip(true_lengths, cfg.link_length_errors, strict=True)]
        if min(approx_lengths) <= 0.0:
            raise ValueError("robot.link_length_errors make an approximate link length <= 0")
        self.true_lengths = np.asarray(true_lengths)
        self.approx_lengths = np.asarray(approx_lengths)
        self.true = MotorKinematics(self.transmission, self._chain(true_lengths))
        self.approx = MotorKinematics(self.transmission, self._chain(approx_lengths))

    def _chain(self, lengths: list[float]) -> SerialKinematics:
        rows = dh_rows(list(self.cfg.dh_alpha), list(self.cfg.dh_theta_offset), lengths)
        return SerialKinematics(rows, lengths[6])

    @property
    def n_motors(self) -> int:
        """Number of active motors (the dimension of θ everywhere downstream)."""
        return self.transmission.n_active

    @property
    def motor_names(self) -> list[str]:
        return [self.cfg.motor_names[i] for i in self.cfg.active_motors]

    def _active(self, values: list[float]) -> np.ndarray:
        return np.asarray([values[i] for i in self.cfg.active_motors], dtype=float)

    @property
    def position_bounds(self) -> np.ndarray:
        """±θ_M of the active motors [rad], shape (n,)."""
        return self._active(self.cfg.motor_position_bounds)

    @property
    def velocity_bounds(self) -> np.ndarray:
        """±θ̇_M of the active motors [rad/s], shape (n,)."""
        return self._active(self.cfg.motor_velocity_bounds)

    @property
    def torque_bounds(self) -> np.ndarray:
        """±τ_M of the active motors [N·m], shape (n,)."""
        return self._active(self.cfg.motor_torque_bounds)

    def describe(self) -> dict[str, Any]:
        """JSON-able description recorded in artifact manifests."""
        return {
            "name": self.cfg.name,
            "motor_names": self.motor_names,
            "joint_names": list(self.cfg.joint_names),
            "n_motors": self.n_motors,
            "true_link_lengths_m": self.true_lengths.tolist(),
            "approx_link_lengths_m": self.approx_lengths.tolist(),
            "motor_position_bounds_rad": self.position_bounds.tolist(),
            "motor_velocity_bounds_rad_s": self.velocity_bounds.tolist(),
            "motor_torque_bounds_Nm": self.torque_bounds.tolist(),
        }
