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


@pytest.mark.parametrize("base", ["real", "real_cover"])
def test_tip_experiments_are_their_study_with_tracker_feedback(base: str) -> None:
    from himpc_cli.hydra_bridge import compose_config, split_hydra

    def experiment(name: str):
        return split_hydra(compose_config("reproduce", [f"experiment={name}"]))[0].experiment

    plain, tip = experiment(base), experiment(f"{base}_tip")
    assert list(tip.track) == [*plain.track, "controller.feedback=tip"]
    for key in ("collect", "train_bnn", "evaluate_model", "controllers", "tracks"):
        assert list(tip[key]) == list(plain[key]), key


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


def _stage(*args: str) -> str:
    """Run a CLI stage; its artifact id (the last output line)."""
    from typer.testing import CliRunner

    from himpc_cli.cli import app

    result = CliRunner().invoke(app, list(args))
    assert result.exit_code == 0, result.output
    return result.output.strip().splitlines()[-1]


@pytest.mark.slow
def test_tracker_feedback_lowers_the_error_on_a_short_real_circle(tmp_path) -> None:
    """experiment=real_smoke's data and BNNs, then Hi-MPC on an 8 s circle through the
    emulated CANopen robot with every defect and the 5 Hz tracker: with
    controller.feedback=tip (one frame per control period, experiment=real_tip's track
    settings) the mean ‖e‖ read by the tracker is lower than without and the run
    completes. The smoke BNNs (30 epochs on 300 samples) have a σ_P of tens of mm along
    the circle, so the observer's σ gate is widened to 5 cm for them (at the default
    gate it would hardly take a measurement in)."""
    import json
    from pathlib import Path

    from himpc_cli.hydra_bridge import compose_config, split_hydra
    from himpc_cli.store import ArtifactStore

    root = f"paths.root={tmp_path / 'store'}"
    exp = split_hydra(compose_config("reproduce", ["experiment=real_smoke"]))[0].experiment
    tip = split_hydra(compose_config("reproduce", ["experiment=real_tip"]))[0].experiment
    assert list(tip.track) == [
        *split_hydra(compose_config("reproduce", ["experiment=real"]))[0].experiment.track,
        "controller.feedback=tip",
    ]
    dataset = _stage("collect", *exp.collect, root)
    model = _stage("train-bnn", *exp.train_bnn, f"dataset={dataset}", root)
    track = [*exp.track, "controller=himpc_real", "path=circle_real", f"model={model}", root]
    store = ArtifactStore(tmp_path / "store")
    metrics = {}
    for feedback in ("none", "tip"):
        gate = ["controller.observer.sigma_gate=0.05"] if feedback == "tip" else []
        run = _stage("track", *track, f"controller.feedback={feedback}", *gate)
        folder = Path(store.path("runs", run))
        metrics[feedback] = json.loads((folder / "metrics.json").read_text())
    assert all(m["completed"] and m["rejected_commands"] == 0 for m in metrics.values())
    assert metrics["tip"]["feedback"] == "tip"
    assert metrics["tip"]["err_norm_mean_mm"] < 0.8 * metrics["none"]["err_norm_mean_mm"]
