"""The interface every robot backend implements (simulation now, hardware later).

A backend owns one robot driven in motor-position mode. The caller commands motor positions
θ_cmd once per control period; the backend moves its reference from the previous command to
the new one linearly over the period (with the matching constant velocity feedforward
(θ_cmd − θ_prev) / period) and returns what its sensors read at the end of the period.

Free of simulator types on purpose: only numpy arrays and floats cross this boundary.
SI units throughout: s, rad, rad/s, N·m, m. Vectors are flat numpy arrays: (n,) over the
n active motors, (3,) for the tip position in the robot's base frame.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np


class CommandRejected(ValueError):
    """A motor command the backend refuses, its last safety layer: non-finite, outside the
    motor position bounds, or needing a speed beyond the motor velocity bounds over the
    period. The robot does not move and the reference keeps the previous command."""


@dataclass(frozen=True)
class Observation:
    """One sample of the robot's sensors, taken at ``time``.

    ``tau`` and ``tip`` are what a sensor reads (measurement noise included); ``tau_true``
    and ``tip_true`` are the noiseless values (known in simulation, equal to the measured
    ones or NaN on hardware without ground truth).
    """

    time: float
    """Backend time since the last reset [s]."""
    theta: np.ndarray
    """Measured motor positions [rad], shape (n,)."""
    theta_dot: np.ndarray
    """Measured motor velocities [rad/s], shape (n,)."""
    tau: np.ndarray
    """Measured motor torques [N·m], shape (n,) (noisy)."""
    tau_true: np.ndarray
    """Noiseless motor torques [N·m], shape (n,)."""
    tip: np.ndarray
    """Measured tip position in the base frame [m], shape (3,) (noisy)."""
    tip_true: np.ndarray
    """Noiseless tip position in the base frame [m], shape (3,)."""


@runtime_checkable
class Backend(Protocol):
    """A robot commanded in motor positions, one control period at a time."""

    @property
    def n_motors(self) -> int:
        """Number of commanded (active) motors n."""
        ...

    @property
    def time(self) -> float:
        """Time since the last reset [s]."""
        ...

    def reset(self) -> Observation:
        """Bring the robot to the straight home configuration θ = 0 at rest, set the time
        to 0 and the reference to θ = 0; return the observation there."""
        ...

    def step(self, theta_cmd: np.ndarray, period: float) -> Observation:
        """Command motor positions ``theta_cmd`` [rad], shape (n,), to be reached at the end
        of a control period of ``period`` [s]; run the period and return the observation at
        its end. Raises ``CommandRejected`` (robot unmoved) for a non-finite command, one
        outside the position bounds, or one needing a speed beyond the velocity bounds."""
        ...

    def observe(self) -> Observation:
        """The observation at the current time (the one the last ``reset``/``step``
        returned: time does not advance between periods)."""
        ...

    def close(self) -> None:
        """Release the backend's resources; it cannot be used afterwards."""
        ...


def check_command(
    theta_cmd: np.ndarray,
    theta_prev: np.ndarray,
    period: float,
    position_bounds: np.ndarray,
    velocity_bounds: np.ndarray,
    motor_names: list[str],
) -> np.ndarray:
    """Validate a motor command against the bounds; return it as a float array (n,).

    ``theta_prev`` (n,) is the previous command [rad], ``period`` [s], the bounds (n,) are
    symmetric ±[rad] and ±[rad/s]. Raises ``CommandRejected`` naming the motor and value,
    or ``ValueError`` for a wrong shape or a non-positive period.
    """
    if not (np.isfinite(period) and period > 0.0):
        raise ValueError(f"control period must be a positive number of seconds, got {period}")
    theta = np.asarray(theta_cmd, dtype=float)
    n = len(motor_names)
    if theta.shape != (n,):
        theta = theta.reshape(-1)
        if theta.shape != (n,):
            raise ValueError(
                f"motor command must have {n} entries, got shape {np.shape(theta_cmd)}"
            )
    speeds = (theta - theta_prev) / period
    if (
        np.all(np.isfinite(theta))
        and np.all(np.abs(theta) <= position_bounds)
        and np.all(np.abs(speeds) <= velocity_bounds * (1.0 + 1e-9))
    ):
        return theta.copy()
    for i, name in enumerate(motor_names):
        value = theta[i]
        if not np.isfinite(value):
            raise CommandRejected(f"motor {i} ({name}): command {value} is not finite")
        if abs(value) > position_bounds[i]:
            raise CommandRejected(
                f"motor {i} ({name}): command {value:.6g} rad is outside "
                f"the position bounds ±{position_bounds[i]:.6g} rad"
            )
        speed = (value - theta_prev[i]) / period
        if abs(speed) > velocity_bounds[i] * (1.0 + 1e-9):
            raise CommandRejected(
                f"motor {i} ({name}): command {value:.6g} rad from {theta_prev[i]:.6g} rad in "
                f"{period:.6g} s needs {speed:.6g} rad/s, beyond the velocity bounds "
                f"±{velocity_bounds[i]:.6g} rad/s"
            )
    raise AssertionError("unreachable: some bound was violated")
