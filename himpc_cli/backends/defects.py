"""The real robot's sources of error (paper IV-B-2), as a layer of the DART backend.

The paper names them: backlash and hysteresis in the tendon transmission, a low-level
position controller that does not reach the commanded motor positions exactly, the EM
tracker's low rate (5 Hz) and noise, and an initial positioning error from the manual
straightening to home (tendons slack or stretched). ``backend=dart_real`` switches them
on (``DefectsConfig``); each has its size in config and is off at 0.

The chain, per motor, evaluated every internal time step dt of the simulation::

    r(t)   commanded reference: linear from the previous command to the new one over
           the control period (the backend contract)
    θ_m    motor (encoder) position: the drive's position loop, a first-order lag of time
           constant τ toward r that stops once |r − θ_m| ≤ δ (stiction deadband): it
           settles up to δ short of the command, on the side it came from:
               e = r − θ_m;  θ_m ← θ_m + (1 − e^(−dt/τ)) (e − sign(e) δ)  if |e| > δ
           (τ = 0: the motor jumps to r − sign(e) δ)
    θ_b    after the gearbox/capstan backlash, a play operator of total width b:
               θ_b ← min(max(θ_b, θ_m − b/2), θ_m + b/2)
    θ_t    tendon-side motor angle, after the tendons' friction hysteresis, a Dahl
           model: a lag z that builds up toward ±h along the motor travel (length
           constant κ), exact for a monotone move of Δ = θ_b,new − θ_b,old:
               z ← s h + (z − s h) e^(−|Δ|/κ),  s = sign(Δ);   θ_t = θ_b − z + θ_0
           with θ_0 the homing offset of the session (below).

The joints follow q(θ_t). The encoders read θ_m (so the models see the motor side, the
tip depends on the tendon side: the data carry the hysteresis) and θ̇_m; the torque is
L(θ_t)ᵀ τ_j; θ̇_m is the mean over the period (a drive's filtered velocity: the
stick-slip in the deadband makes the instantaneous one 0 or a spike). At ``reset`` the
motors are zeroed with the tool "straightened by hand": θ_0 ~ N(0, diag(home_offset_std²)),
drawn from (seed, session) so that every session (collection, a tracking run) starts
from its own offset; the joints start at q(θ_0).
The tracker delivers a frame every 1/rate s: a new noisy tip reading is taken at the end
of the first control period that passes a frame time and held until the next one.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from himpc_cli.config.constraints import checked


@dataclass
class DefectsConfig:
    """Sizes of the emulated real robot's defects (see the module docstring). Motor
    lists have one entry per motor of the full robot (θ_R, θ_e1, θ_e2, θ_W, θ_j1); the
    inactive ones are ignored. 0 switches a defect off; ``enabled: false`` all of them."""

    enabled: bool = True
    """Master switch: false runs the ideal DART robot (the ``dart`` backend's physics)."""
    backlash: list[float] = checked(factory=lambda: [0.0, 0.6, 0.6, 0.6, 0.6], ge=0.0)
    """Total play b of each motor's gearbox and capstan [rad of motor]."""
    hysteresis: list[float] = checked(factory=lambda: [0.0, 0.4, 0.4, 0.4, 0.4], ge=0.0)
    """Saturation h of the tendon-friction lag (Dahl model) [rad of motor]."""
    hysteresis_length: list[float] = checked(factory=lambda: [1.0, 1.5, 1.5, 1.5, 1.5], gt=0.0)
    """Motor travel κ over which the lag builds up to 1 − 1/e of h [rad], > 0."""
    position_lag: float = checked(0.03, ge=0.0)
    """Time constant τ of the drives' position loop [s] (0: no lag)."""
    position_deadband: list[float] = checked(factory=lambda: [0.0, 0.1, 0.1, 0.1, 0.1], ge=0.0)
    """Deadband δ within which the drive stops short of the command [rad]."""
    home_offset_std: list[float] = checked(factory=lambda: [0.0, 0.3, 0.3, 0.3, 0.3], ge=0.0)
    """Std of the homing offset θ_0 drawn at every reset [rad of motor]."""
    session: int = checked(0, ge=0)
    """Index of the homing session: θ_0 is drawn from (seed, session); give a tracking
    run another session than its collection (it was homed anew)."""
    tracker_rate: float = checked(5.0, ge=0.0)
    """EM tracker frame rate [Hz]: the tip reading is updated at this rate and held in
    between (0: a new reading at every observation). Its noise is ``noise.tip_position_std``."""

    def active(self) -> bool:
        """Whether any defect acts."""
        return bool(self.enabled) and (
            any(
                v > 0
                for v in (
                    *self.backlash,
                    *self.hysteresis,
                    *self.position_deadband,
                    *self.home_offset_std,
                )
            )
            or self.position_lag > 0
            or self.tracker_rate > 0
        )


def _pick(values: list[float], active: list[int], name: str) -> np.ndarray:
    if len(values) <= max(active):
        raise ValueError(
            f"backend.defects.{name} needs one entry per motor of the robot "
            f"({max(active) + 1}), got {len(values)}"
        )
    out = np.asarray([values[i] for i in active], dtype=float)
    if np.any(out < 0.0) or not np.all(np.isfinite(out)):
        raise ValueError(f"backend.defects.{name} must be finite and non-negative")
    return out


class MotorDefects:
    """State of the defect chain of the n active motors (see the module docstring)."""

    def __init__(self, cfg: DefectsConfig, active: list[int], seed: int) -> None:
        self.cfg = cfg
        self.backlash = _pick(cfg.backlash, active, "backlash")
        self.hysteresis = _pick(cfg.hysteresis, active, "hysteresis")
        self.length = _pick(cfg.hysteresis_length, active, "hysteresis_length")
        self.deadband = _pick(cfg.position_deadband, active, "position_deadband")
        self.home_std = _pick(cfg.home_offset_std, active, "home_offset_std")
        if np.any(self.length <= 0.0):
            raise ValueError("backend.defects.hysteresis_length must be positive")
        if cfg.position_lag < 0.0 or cfg.tracker_rate < 0.0:
            raise ValueError("backend.defects.position_lag and tracker_rate must be >= 0")
        self.lag = float(cfg.position_lag)
        self.tracker_period = 1.0 / cfg.tracker_rate if cfg.tracker_rate > 0 else 0.0
        self._home_rng = np.random.default_rng([int(seed), int(cfg.session), 0x40E])
        self.n = len(active)
        self.reset()

    def reset(self) -> None:
        """Motors zeroed at a freshly drawn homing offset; no play or lag taken up."""
        self.motor = np.zeros(self.n)
        self.motor_velocity = np.zeros(self.n)
        self.play = np.zeros(self.n)
        self.lag_state = np.zeros(self.n)
        self.offset = self._home_rng.normal(0.0, 1.0, self.n) * self.home_std

    def tendon(self) -> np.ndarray:
        """θ_t [rad] (n,): the tendon-side motor angle the joints follow."""
        return self.play - self.lag_state + self.offset

    def advance(self, reference: np.ndarray, dt: float) -> np.ndarray:
        """Move the chain along the reference samples r_k (N, n) [rad], one per internal
        step of ``dt`` [s]; returns θ_t at every step (N, n) [rad]."""
        out = np.empty_like(reference)
        alpha = 1.0 - np.exp(-dt / self.lag) if self.lag > 0.0 else 1.0
        half = 0.5 * self.backlash
        motor, play, lag = self.motor, self.play, self.lag_state
        start = motor.copy()
        for k, r in enumerate(reference):
            error = r - motor
            moving = np.abs(error) > self.deadband
            motor = motor + np.where(moving, alpha * (error - np.sign(error) * self.deadband), 0.0)
            new_play = np.minimum(np.maximum(play, motor - half), motor + half)
            delta = new_play - play
            sign = np.sign(delta)
            lag = np.where(
                delta != 0.0,
                sign * self.hysteresis
                + (lag - sign * self.hysteresis) * np.exp(-np.abs(delta) / self.length),
                lag,
            )
            play = new_play
            out[k] = play - lag + self.offset
        self.motor_velocity = (motor - start) / (dt * len(reference))
        self.motor, self.play, self.lag_state = motor, play, lag
        return out
