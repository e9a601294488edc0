"""Tip feedback beyond the paper: an output-disturbance observer on the measured tip.

The controllers of the paper act on the learned model alone: the true tip is
P(θ) = P̃(θ) + d with d the model's error there, which they never see. With a tip sensor
(noisy measurement P_meas [m] of the true tip) the model's error at the measured θ is
estimated as a slowly varying output disturbance,

    d̂ ← d̂ + L (P_meas − P̃(θ_meas) − d̂)        once per tip measurement,

a first-order low-pass (exponential moving average) of the residual with gain L ∈ (0, 1];
d̂ = 0 before the first measurement. The controllers then track with the corrected
prediction P̃(θ) + d̂, i.e. the primary MPC's reference becomes P_d − d̂ (the secondary's
task equality is relative to the primary's plan, so it carries over) and the
pseudo-inverse's tip error P_d − d̂ − P̃(θ).

Measurements arrive every ``period`` s, a multiple m of the control period Δt: the
observer updates at control steps 0, m, 2m, ... and holds d̂ in between.

The output-disturbance model holds near the data, where the error varies slowly with θ.
Far from them (‖σ_P(θ_meas)‖ above ``sigma_gate``) the error changes with every posture
change, and a d̂ that follows it moves the reference, hence the posture, farther out (a
loop that can drive the posture to a bound). There the gain falls with the model's
spread, L (g / ‖σ_P(θ_meas)‖)² for ‖σ_P‖ > g (``sigma_gate``), so that the secondary
MPC brings the posture back towards the data before the correction takes over.

A tracker whose frame is λ s old when a control step receives it (``latency``) saw the
tip of an earlier posture: the residual then takes the model's tip at the step's time
minus λ, P̃ linearly interpolated between the model tips of the past control steps,
P̃_λ = (1 − f) P̃_{k−j} + f P̃_{k−j−1} with j = ⌊λ / Δt⌋ and f = λ / Δt − j (the oldest
tip kept while fewer steps have passed). λ = 0 pairs the frame with the step's own
P̃(θ_meas).
"""

from __future__ import annotations

import numpy as np

from himpc_cli.control.config import FEEDBACK_KINDS, ObserverConfig


class TipDisturbanceObserver:
    """d̂ [m] (3,) from measured tips, updated every ``period / dt`` control steps."""

    def __init__(self, cfg: ObserverConfig, dt: float) -> None:
        if not 0.0 < cfg.gain <= 1.0:
            raise ValueError(f"observer gain must be in (0, 1], got {cfg.gain}")
        if not (dt > 0.0 and cfg.period > 0.0):
            raise ValueError("observer period and control period must be > 0")
        ratio = cfg.period / dt
        every = int(round(ratio))
        if every < 1 or abs(ratio - every) > 1e-9 * max(1.0, ratio):
            raise ValueError(
                f"observer period {cfg.period:g} s must be a positive multiple "
                f"of the control period {dt:g} s"
            )
        if not cfg.sigma_gate >= 0.0:
            raise ValueError(f"observer sigma_gate must be >= 0 [m], got {cfg.sigma_gate}")
        if not (np.isfinite(cfg.latency) and cfg.latency >= 0.0):
            raise ValueError(f"observer latency must be >= 0 [s], got {cfg.latency}")
        self.gain = float(cfg.gain)
        self.sigma_gate = float(cfg.sigma_gate)
        self.every = every
        """Control steps per tip measurement [-]."""
        self.lag_steps = float(cfg.latency) / dt
        """λ / Δt: the frame's age in control periods [-]."""
        self.reset()

    def reset(self) -> None:
        """d̂ = 0, no past model tips, next control step takes a measurement."""
        self.estimate = np.zeros(3)
        """d̂ [m] (3,)."""
        self._step = 0
        self._history: list[np.ndarray] = []
        """Model tips P̃ [m] (3,) of the latest control steps, newest last (latency > 0)."""

    def _model_tip_at_frame(self, tip_model: np.ndarray) -> np.ndarray:
        """P̃ [m] (3,) at the frame's time: this step's ``tip_model`` for λ = 0, else the
        interpolation of the module docstring over the kept model tips."""
        if self.lag_steps == 0.0:
            return tip_model
        whole = int(np.floor(self.lag_steps))
        frac = self.lag_steps - whole
        self._history.append(tip_model.copy())
        del self._history[: max(0, len(self._history) - (whole + 2))]
        newest = len(self._history) - 1

        def back(j: int) -> np.ndarray:
            return self._history[max(0, newest - j)]

        return (1.0 - frac) * back(whole) + frac * back(whole + 1)

    def update(
        self,
        tip_measured: np.ndarray | None,
        tip_model: np.ndarray,
        tip_std: np.ndarray | None = None,
    ) -> np.ndarray:
        """One control step: if a measurement is due, fold in the residual
        P_meas − P̃(θ_meas) [m] (3,) (P̃ at the frame's time with a latency) with gain L,
        scaled by (g / ‖σ_P‖)² where ‖σ_P(θ_meas)‖ (``tip_std`` [m] (3,)) exceeds the gate
        g; return d̂ [m] (3,) (a copy).

        ``ValueError`` when a measurement is due but ``tip_measured`` is missing or not
        finite (the loop must pass the measured tip in ``ControlState.tip``)."""
        tip_model = self._model_tip_at_frame(np.asarray(tip_model, float))
        if self._step % self.every == 0:
            if tip_measured is None:
                raise ValueError("tip feedback needs the measured tip (ControlState.tip)")
            residual = np.asarray(tip_measured, float) - tip_model
            if residual.shape != (3,) or not np.all(np.isfinite(residual)):
                raise ValueError(
                    f"measured tip must be 3 finite values [m], got "
                    f"{np.asarray(tip_measured).tolist()}"
                )
            gain = self.gain
            if self.sigma_gate > 0.0 and tip_std is not None:
                spread = float(np.linalg.norm(tip_std))
                gain *= min(1.0, (self.sigma_gate / spread) ** 2) if spread > 0 else 1.0
            self.estimate = self.estimate + gain * (residual - self.estimate)
        self._step += 1
        return self.estimate.copy()


def make_observer(feedback: str, cfg: ObserverConfig, dt: float) -> TipDisturbanceObserver | None:
    """The observer of ``feedback = tip``, None for ``none``; ``ValueError`` otherwise."""
    if feedback not in FEEDBACK_KINDS:
        raise ValueError(f"feedback must be one of {', '.join(FEEDBACK_KINDS)}, got {feedback!r}")
    return TipDisturbanceObserver(cfg, dt) if feedback == "tip" else None
