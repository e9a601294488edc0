"""Reference tip paths with a time law, and the time dilation of the MPC scaling factor s.

Path time
    A path is a map τ ↦ P_d(τ) [m] on τ ∈ [0, T] (T = ``duration``), held constant outside
    (P_d(τ) = P_d(T) for τ > T). The path time τ is NOT the wall time t: at every control
    step (period Δt) it advances by the scaling factor s ∈ [0, 1] the controller applied,

        τ_{j+1} = min(T, τ_j + s_j Δt),   t_{j+1} = t_j + Δt,   τ_0 = t_0 = 0,

    so s = 1 replays P_d(t) exactly, s < 1 slows the motion along the SAME geometric path
    (time dilation), and the actual execution time T_act is the wall time t_j at which τ_j
    first reaches T (T_act = T when s ≡ 1, T_act > T otherwise).

MPC reference over the horizon (eq. 5a)
    At step j the MPC predicts N steps. With predicted scalings ŝ_1..ŝ_{N−1} (the shifted
    previous plan; 1 by default) the predicted path times are τ̂_1 = τ_j,
    τ̂_{k+1} = τ̂_k + ŝ_k Δt, and the parameters of the problem are

        P_d,k = P_d(τ̂_k),   ΔP_d,k = P_d(τ̂_k + Δt) − P_d(τ̂_k),   k = 1..N,

    so that the target of the predicted state θ_k, P_d,k + s_k ΔP_d,k, is the linear
    interpolation of the path between τ̂_k and τ̂_k + Δt: P_d(τ̂_k + s_k Δt) to first order.
    For k = 1 that is exactly the path point at τ_{j+1} = τ_j + s_1 Δt, the path time the
    step advances to when s_1 is applied.

Shapes
    Circle of radius r about (c_x, c_y) at height z: φ(τ) = φ_0 + dir 2π q(τ/T),
    q(u) = 10u³ − 15u⁴ + 6u⁵ (zero velocity and acceleration at both ends).
    Square of side a: the corners (c + a/2 (±1, ±1)) in counter-clockwise order (or
    clockwise for ``direction = −1``) from (+, +); each side takes T/4 with the same quintic
    law from corner to corner. P_d(0) is the first corner.
    Polygon, lemniscate (figure-eight) and waypoints: ``control/shapes.py``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from himpc_cli.control.config import PATH_PRESETS, PathConfig
from himpc_cli.control.shapes import SHAPES, Curve, make_curve, quintic

__all__ = ["PathProgress", "ReferencePath", "approach_commands", "make_path", "quintic"]


class ReferencePath:
    """P_d(τ) [m] and its derivative dP_d/dτ [m/s] of one configured path."""

    def __init__(self, cfg: PathConfig) -> None:
        if cfg.shape not in SHAPES:
            raise ValueError(f"path.shape must be one of {', '.join(SHAPES)}, got {cfg.shape!r}")
        if not (cfg.size > 0.0 and cfg.duration > 0.0):
            raise ValueError("path.size and path.duration must be > 0")
        if len(cfg.center) != 2:
            raise ValueError(f"path.center needs 2 entries (x, y) [m], got {len(cfg.center)}")
        if cfg.start not in ("on_path", "home"):
            raise ValueError(f"path.start must be 'on_path' or 'home', got {cfg.start!r}")
        if cfg.direction not in (1, -1):
            raise ValueError(f"path.direction must be 1 or -1, got {cfg.direction}")
        self.cfg = cfg
        self.duration = float(cfg.duration)
        self.center = np.array([cfg.center[0], cfg.center[1], cfg.z], dtype=float)
        half = 0.5 * cfg.size
        order = [(1, 1), (-1, 1), (-1, -1), (1, -1)]
        if cfg.direction < 0:
            order = [order[0], *order[:0:-1]]
        self.corners = np.array(
            [
                [self.center[0] + half * a, self.center[1] + half * b, self.center[2]]
                for a, b in [*order, order[0]]
            ]
        )
        self.curve: Curve | None = None if cfg.shape in ("circle", "square") else make_curve(cfg)

    @property
    def key_times(self) -> np.ndarray:
        """Path times of the corners or waypoints of a polygon / waypoints path, which the
        workspace check includes (empty for the circle and the square) [s]."""
        return np.zeros(0) if self.curve is None else np.asarray(self.curve.key_times)

    def position(self, tau: float | np.ndarray) -> np.ndarray:
        """P_d(τ) [m], shape (3,) for a scalar τ [s], (M, 3) for an array."""
        return self._evaluate(tau)[0]

    def velocity(self, tau: float | np.ndarray) -> np.ndarray:
        """dP_d/dτ [m/s], same shapes as ``position`` (0 outside [0, T])."""
        return self._evaluate(tau)[1]

    def _evaluate(self, tau: float | np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        scalar = np.ndim(tau) == 0
        t = np.clip(np.atleast_1d(np.asarray(tau, dtype=float)), 0.0, self.duration)
        inside = (np.atleast_1d(tau) > 0.0) & (np.atleast_1d(tau) < self.duration)
        if self.curve is not None:
            pos, vel = self.curve.evaluate(t)
        elif self.cfg.shape == "circle":
            q, dq = quintic(t / self.duration)
            phi = self.cfg.start_angle + self.cfg.direction * 2.0 * np.pi * q
            dphi = self.cfg.direction * 2.0 * np.pi * dq / self.duration
            r = self.cfg.size
            pos = np.column_stack(
                [
                    self.center[0] + r * np.cos(phi),
                    self.center[1] + r * np.sin(phi),
                    np.full_like(phi, self.center[2]),
                ]
            )
            vel = np.column_stack(
                [-r * np.sin(phi) * dphi, r * np.cos(phi) * dphi, np.zeros_like(phi)]
            )
        else:
            side_time = self.duration / 4.0
            side = np.minimum((t // side_time).astype(int), 3)
            q, dq = quintic((t - side * side_time) / side_time)
            start, end = self.corners[side], self.corners[side + 1]
            pos = start + q[:, None] * (end - start)
            vel = (dq / side_time)[:, None] * (end - start)
        vel = vel * inside[:, None]
        return (pos[0], vel[0]) if scalar else (pos, vel)

    def horizon(
        self, tau: float, n: int, dt: float, s_pred: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """(P_d,k, ΔP_d,k) for k = 1..n, each (n, 3) [m], from path time ``tau`` [s] with
        predicted scalings ``s_pred`` (n − 1,) in [0, 1] (default ones); see module doc."""
        s = np.ones(max(n - 1, 0)) if s_pred is None else np.clip(np.asarray(s_pred), 0, 1)
        if s.shape != (max(n - 1, 0),):
            raise ValueError(f"s_pred must have {n - 1} entries, got {s.shape}")
        taus = tau + dt * np.concatenate([[0.0], np.cumsum(s)])
        p0 = self.position(taus)
        return p0, self.position(taus + dt) - p0


@dataclass
class PathProgress:
    """The path time τ and the wall time t of a run (see module docstring)."""

    path: ReferencePath
    tau: float = 0.0
    """Path time τ [s]."""
    time: float = 0.0
    """Wall (control) time t [s]."""
    t_act: float | None = None
    """Wall time at which τ reached T [s] (None while running)."""
    history: list[float] = field(default_factory=list)
    """Applied scaling factors s_j, one per step."""

    @property
    def finished(self) -> bool:
        """Whether τ has reached T."""
        return self.t_act is not None

    def reference(
        self, n: int, dt: float, s_pred: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """The horizon reference (P_d,k, ΔP_d,k) (n, 3) each, at the current τ."""
        return self.path.horizon(self.tau, n, dt, s_pred)

    def advance(self, s: float, dt: float) -> None:
        """One control step: τ ← min(T, τ + s Δt), t ← t + Δt; sets ``t_act`` when τ = T."""
        if not 0.0 <= s <= 1.0 + 1e-9:
            raise ValueError(f"scaling factor must be in [0, 1], got {s}")
        s = min(float(s), 1.0)
        self.tau = min(self.path.duration, self.tau + s * dt)
        self.time += dt
        self.history.append(s)
        if self.t_act is None and self.tau >= self.path.duration - 1e-9 * dt:
            self.tau = self.path.duration
            self.t_act = self.time


def make_path(cfg: PathConfig | str) -> ReferencePath:
    """A path from its config or the name of a preset (``circle``, ``square``,
    ``circle10``)."""
    if isinstance(cfg, str):
        if cfg not in PATH_PRESETS:
            raise ValueError(f"unknown path {cfg!r}; known: {sorted(PATH_PRESETS)}")
        cfg = PATH_PRESETS[cfg]
    return ReferencePath(cfg)


def approach_commands(
    theta_start: np.ndarray,
    theta_goal: np.ndarray,
    period: float,
    velocity_bounds: np.ndarray,
    speed_fraction: float = 0.2,
) -> np.ndarray:
    """Motor commands (M, n) [rad], one per period, moving from ``theta_start`` to
    ``theta_goal`` with a quintic law at peak speeds ≤ ``speed_fraction`` of the velocity
    bounds (used to bring the robot from home to the first point of an ``on_path`` path)."""
    delta = np.asarray(theta_goal, float) - np.asarray(theta_start, float)
    peak = 1.875 * np.max(np.abs(delta) / (speed_fraction * np.asarray(velocity_bounds)))
    steps = max(1, int(np.ceil(peak / period)))
    q, _ = quintic(np.arange(1, steps + 1) / steps)
    return np.asarray(theta_start, float) + q[:, None] * delta
