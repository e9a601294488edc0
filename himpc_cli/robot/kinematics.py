"""Forward kinematics of the tool as a modified (Craig) Denavit-Hartenberg chain.

Frame i+1 follows frame i by  T_i = RotX(α_i) · TransX(a_i) · RotZ(q_i + δ_i) · TransZ(d_i),
joint i turning about z_{i+1}; the tip sits at TransX(ℓ_tip) in the last frame. With the
project's geometry the link lengths ℓ_0..ℓ_6 enter as d_0 = ℓ_0 (shaft end to elbow 1),
a_i = ℓ_{i-1} for i = 2..6, and ℓ_tip = ℓ_6; a_0 = a_1 = 0 and d_i = 0 otherwise. At q = 0
the tool is straight along +z of the base frame and the tip is at (0, 0, Σℓ).

Written once against ``MathOps``: the same functions return numpy arrays or CasADi
expressions. Positions in metres, angles in radians.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from himpc_cli.robot.mathops import NUMPY, MathOps


@dataclass(frozen=True)
class DHRow:
    """One modified-DH row: α_i [rad], a_i [m], δ_i [rad] (joint offset), d_i [m]."""

    alpha: float
    a: float
    theta_offset: float
    d: float


def dh_rows(alpha: list[float], theta_offset: list[float], lengths: list[float]) -> list[DHRow]:
    """The DH table of the 7-joint chain from the 7 link lengths [m] (see module doc)."""
    if not (len(alpha) == len(theta_offset) == len(lengths) == 7):
        raise ValueError("the DH chain needs 7 twists, 7 joint offsets and 7 link lengths")
    a = [0.0, 0.0, *lengths[1:6]]
    d = [lengths[0], 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
    return [DHRow(alpha[i], a[i], theta_offset[i], d[i]) for i in range(7)]


def _rot_x(angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


class SerialKinematics:
    """Tip position and frames of a DH chain as functions of the joint angles q (7, 1)."""

    def __init__(self, rows: list[DHRow], tip_length: float) -> None:
        self.rows = rows
        self.tip_length = float(tip_length)

    def joint_frames(self, q: Any, ops: MathOps = NUMPY) -> tuple[list[Any], list[Any], Any]:
        """Rotations R_{i+1} (3, 3) and origins o_{i+1} (3, 1) of every joint frame in the
        base frame, and the tip position (3, 1) [m]."""
        rot = ops.matrix(np.eye(3).tolist())
        pos = ops.column([0.0, 0.0, 0.0])
        rotations, origins = [], []
        for i, row in enumerate(self.rows):
            pos = pos + rot @ ops.column([row.a, 0.0, 0.0])
            rot = rot @ ops.matrix(_rot_x(row.alpha).tolist())
            angle = q[i, 0] + row.theta_offset
            c, s = ops.cos(angle), ops.sin(angle)
            rot = rot @ ops.matrix([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
            pos = pos + rot[:, 2:3] * row.d
            rotations.append(rot)
            origins.append(pos)
        tip = pos + rot[:, 0:1] * self.tip_length
        return rotations, origins, tip

    def tip_position(self, q: Any, ops: MathOps = NUMPY) -> Any:
        """P_q(q) [m], shape (3, 1)."""
        return self.joint_frames(q, ops)[2]

    def joint_jacobian(self, q: Any, ops: MathOps = NUMPY) -> Any:
        """Geometric position Jacobian ∂P/∂q [m/rad], shape (3, 7): column i = z_i × (P − o_i)."""
        rotations, origins, tip = self.joint_frames(q, ops)
        columns = [ops.cross(r[:, 2:3], tip - o) for r, o in zip(rotations, origins, strict=True)]
        return ops.hstack(columns)
