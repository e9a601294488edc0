"""Hysteresis-aware model inputs (beyond the paper; its stated future work).

Backlash and tendon hysteresis make the tip at a motor position depend on the direction
the motor last moved. The real collection (``collection=real``) therefore also records,
per motor, the direction of its last command move d_i ∈ {−1, +1} (``theta_dir_{i}``):
d_i = sign(θ_cmd,i,k − θ_cmd,i,k−1), held while the command stands still (|Δ| ≤
``tolerance``). A controller knows it exactly (its own commands) and it is constant between
reversals. ``bnn=micro_iges_real_dir`` puts it among the kinematic inputs; the paper's
model (``bnn=micro_iges_real``) ignores it.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

TOLERANCE = 1e-9
"""Command steps at most this large [rad] keep the previous direction."""


def command_directions(
    commands: np.ndarray, initial: np.ndarray | None = None, tolerance: float = TOLERANCE
) -> np.ndarray:
    """d (N, n) ∈ {−1, +1} of the commands (N, n) [rad]: the sign of each motor's last
    move, held through standstills; ``initial`` (n,) the direction before the first
    command (default +1)."""
    commands = np.asarray(commands, dtype=float)
    out = np.empty_like(commands)
    current = np.ones(commands.shape[1]) if initial is None else np.asarray(initial, float)
    previous = commands[0]
    for k, row in enumerate(commands):
        step = row - previous
        current = np.where(np.abs(step) > tolerance, np.sign(step), current)
        out[k] = current
        previous = row
    return out


def add_direction_columns(frame: pd.DataFrame, n_motors: int) -> pd.DataFrame:
    """The frame with ``theta_dir_{i}`` columns from its ``theta_cmd_{i}`` (rows in time
    order; the first row's direction is that of the move to the second)."""
    commands = frame[[f"theta_cmd_{i}" for i in range(n_motors)]].to_numpy()
    first = np.sign(commands[min(1, len(commands) - 1)] - commands[0])
    directions = command_directions(commands, np.where(first == 0.0, 1.0, first))
    out = frame.copy()
    for i in range(n_motors):
        out[f"theta_dir_{i}"] = directions[:, i]
    return out
