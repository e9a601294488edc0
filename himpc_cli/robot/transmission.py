"""Motor-to-joint tendon transmission q = q(θ) of a tendon-driven tool (paper eq. 1).

Joint 0 is the roll, geared directly:  q_0 = θ_0 / G_R.

Joints 1..6 are pin joints each driven by an antagonistic tendon pair. A tendon that
crosses pin joint i at an in-plane offset D_ki from the pivot (routed through holes at the
same distance from the pivot on both links) changes the mean length of its pair by

    Δℓ_ki(q_i) = 2 D_ki sin(q_i / 2),

exactly, for any hole distance along the links (the two holes lie on one circle about the
pivot, and the pair's length difference is the difference of the two chords). The tendon
of joint k also crosses every proximal joint i < k, so its total length change is
Σ_{i≤k} 2 D_ki sin(q_i/2). At the drive unit, motor m = m(k) turns its capstan of radius
r_m through a gearbox of ratio n_m; the two capstans of an elbow are geared 1:2, so the
tendon of joint k is pulled by c_k r_m θ_m / n_m with c_k ∈ {1, 2}. Equating both sides:

    2 D s = B θ,   s_k = sin(q_k / 2),   B_{k,m(k)} = c_k r_m / n_m,

so with the constant matrix M = (2D)⁻¹ B (D lower-triangular, positive diagonal)

    q_k = 2 arcsin((M θ)_k),              k = 1..6,
    L = ∂q/∂θ:  L_0· = e_0ᵀ / G_R,   L_k· = 2 M_k· / sqrt(1 − (Mθ)_k²),
    τ_mot = Lᵀ τ_j.

The map is smooth and invertible wherever |Mθ| < 1, which holds over the whole motor
bound box for the default parameters (checked by ``max_sine_over_bounds``). The inverse
θ(q) takes the least-squares motor vector of the tendon equations, exact on the image
of q(θ): θ_0 = G_R q_0, θ_{1..4} = B⁺ (2 D sin(q/2)).
"""

from __future__ import annotations

import itertools
from typing import Any

import numpy as np

from himpc_cli.robot.config import RobotConfig
from himpc_cli.robot.mathops import NUMPY, MathOps

N_JOINTS = 7
N_MOTORS = 5


class Transmission:
    """The tendon transmission of one robot, restricted to its active motors.

    All methods take motor positions θ of the active motors as a column (n_active, 1):
    a numpy array [rad] or a CasADi expression, with the matching ``ops`` backend.
    """

    def __init__(self, cfg: RobotConfig) -> None:
        tcfg = cfg.transmission
        self.active = list(cfg.active_motors)
        self.gear_roll = float(tcfg.roll_gear_ratio)
        offsets = np.asarray(tcfg.tendon_offsets, dtype=float)
        if offsets.shape != (N_JOINTS - 1, N_JOINTS - 1):
            raise ValueError(f"robot.transmission.tendon_offsets must be 6x6, got {offsets.shape}")
        if np.any(np.triu(offsets, 1) != 0.0) or np.any(np.diag(offsets) <= 0.0):
            raise ValueError(
                "robot.transmission.tendon_offsets must be lower-triangular "
                "with a positive diagonal"
            )
        full_b = np.zeros((N_JOINTS - 1, N_MOTORS))
        pairs = zip(tcfg.tendon_motor, tcfg.capstan_coupling, strict=True)
        for k, (motor, coupling) in enumerate(pairs):
            full_b[k, motor] = coupling * tcfg.capstan_radius[motor] / tcfg.gear_ratio[motor]
        self.offsets = offsets
        self.tendon_gain_full = full_b
        self.sine_map_full = np.linalg.solve(2.0 * offsets, full_b)
        self.sine_map = self.sine_map_full[:, self.active]
        self.roll_column = self.active.index(0) if 0 in self.active else None
        tendon_motors = [m for m in range(1, N_MOTORS) if m in self.active]
        self._tendon_motor_columns = [self.active.index(m) for m in tendon_motors]
        self._tendon_pinv = np.linalg.pinv(full_b[:, tendon_motors])

    @property
    def n_active(self) -> int:
        return len(self.active)

    def sines(self, theta: Any) -> Any:
        """s = sin(q_{1..6}/2) = M θ, shape (6, 1)."""
        return self.sine_map @ theta

    def joint_positions(self, theta: Any, ops: MathOps = NUMPY) -> Any:
        """q(θ) [rad], shape (7, 1)."""
        roll = theta[self.roll_column, 0] / self.gear_roll if self.roll_column is not None else 0.0
        return ops.vstack([ops.column([roll]), 2.0 * ops.arcsin(self.sines(theta))])

    def jacobian(self, theta: Any, ops: MathOps = NUMPY) -> Any:
        """L(θ) = ∂q/∂θ [rad/rad], shape (7, n_active)."""
        roll_row = np.zeros((1, self.n_active))
        if self.roll_column is not None:
            roll_row[0, self.roll_column] = 1.0 / self.gear_roll
        s = self.sines(theta)
        rows = [ops.matrix(roll_row.tolist())]
        for k in range(N_JOINTS - 1):
            gain = 2.0 / ops.sqrt(1.0 - s[k, 0] * s[k, 0])
            rows.append(gain * ops.matrix([self.sine_map[k].tolist()]))
        return ops.vstack(rows)

    def motor_torques(self, theta: Any, joint_torques: Any, ops: MathOps = NUMPY) -> Any:
        """τ_mot = L(θ)ᵀ τ_j [N·m], shape (n_active, 1), from joint torques (7, 1)."""
        return self.jacobian(theta, ops).T @ joint_torques

    def motor_positions(self, q: np.ndarray) -> np.ndarray:
        """Inverse map θ(q) [rad], shape (n_active, 1), least squares off the image."""
        q = np.asarray(q, dtype=float).reshape(N_JOINTS, 1)
        theta = np.zeros((self.n_active, 1))
        if self.roll_column is not None:
            theta[self.roll_column, 0] = self.gear_roll * q[0, 0]
        pulls = 2.0 * self.offsets @ np.sin(q[1:] / 2.0)
        theta[self._tendon_motor_columns, :] = self._tendon_pinv @ pulls
        return theta

    def motor_velocities(self, theta: np.ndarray, q_dot: np.ndarray) -> np.ndarray:
        """θ̇ = L⁺ q̇ [rad/s], shape (n_active, 1), least squares off the image."""
        lmat = self.jacobian(np.asarray(theta, dtype=float).reshape(-1, 1))
        return np.linalg.lstsq(lmat, np.asarray(q_dot, dtype=float).reshape(-1, 1), rcond=None)[0]

    def max_sine_over_bounds(self, bounds: np.ndarray) -> float:
        """max |M θ| over the corners of the box |θ| ≤ bounds (the maximum of a linear map
        over a box sits at a corner); must stay < 1 for q(θ) to be defined."""
        bounds = np.asarray(bounds, dtype=float)
        corners = np.array(list(itertools.product([-1.0, 1.0], repeat=self.n_active)))
        return float(np.max(np.abs(corners * bounds @ self.sine_map.T)))
