"""Tip feedback on the real robot: the observer's frame-latency compensation (fast) and,
at smoke sizes on the emulated real robot (slow), the tracker feedback."""

from __future__ import annotations

import numpy as np
import pytest

from himpc_cli.control import ObserverConfig, TipDisturbanceObserver
from himpc_cli.tracking.config import ControllerConfig

DT = 0.2


def _ramp_run(latency: float, lag: float, steps: int = 30) -> np.ndarray:
    """d̂ after ``steps`` steps of a tip moving at a constant velocity with a constant
    disturbance, read by a tracker whose frames are ``lag`` s old; observer ``latency``."""
    velocity = np.array([2e-3, -1e-3, 5e-4])  # [m/s]
    offset = np.array([1e-3, 2e-3, -1e-3])  # the model's error d [m]
    obs = TipDisturbanceObserver(ObserverConfig(gain=0.5, latency=latency), dt=DT)
    estimate = np.zeros(3)
    for k in range(steps):
        t = k * DT
        tip_model = velocity * t  # P̃(θ_meas) at the step
        frame = velocity * max(0.0, t - lag) + offset  # the true tip λ s ago
        estimate = obs.update(frame, tip_model)
    return estimate - offset


@pytest.mark.parametrize("lag", [0.1, 0.3, 0.45])
def test_latency_compensation_removes_the_lag_bias(lag: float) -> None:
    uncompensated = _ramp_run(0.0, lag)
    compensated = _ramp_run(lag, lag)
    # without it the estimate is off by the tip's travel during the frame's age
    np.testing.assert_allclose(uncompensated, -np.array([2e-3, -1e-3, 5e-4]) * lag, atol=1e-8)
    np.testing.assert_allclose(compensated, 0.0, atol=1e-9)


def test_zero_latency_is_the_observer_without_the_key_and_keeps_run_ids() -> None:
    rng = np.random.default_rng(0)
    plain = TipDisturbanceObserver(ObserverConfig(gain=0.3), dt=DT)
    zero = TipDisturbanceObserver(ObserverConfig(gain=0.3, latency=0.0), dt=DT)
    for _ in range(10):
        meas, model = rng.normal(size=3), rng.normal(size=3)
        assert np.array_equal(plain.update(meas, model), zero.update(meas, model))
    with pytest.raises(ValueError, match="latency"):
        TipDisturbanceObserver(ObserverConfig(latency=float("nan")), dt=DT)
    import dataclasses

    for latency, present in ((0.0, False), (0.05, True)):
        cfg = ControllerConfig(feedback="tip", observer=ObserverConfig(latency=latency))
        chosen = cfg.effective(dataclasses.asdict(cfg))
        assert ("latency" in chosen["observer"]) is present
        assert chosen["observer"]["gain"] == 0.3
