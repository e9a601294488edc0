"""Faults inside a closed-loop run, injected through the real ``himpc track`` stage: a
model that returns NaN from step k, a controller (solver) that raises, a backend that
raises, a controller that returns a non-finite command, and a storm of rejected
commands. Each run must stop (or hold) safely and still be stored, inspectable, with
``completed: false``, the fault, the ``/events`` record and the log up to the fault; and
``compare`` must mark it.

One smoke store per module; the runs use the pseudo-inverse on a 6 s circle (30
tracking steps after the approach), so each takes a second or two.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from cli_helpers import himpc, last_line, smoke_store
from mcap.reader import make_reader

import himpc_cli.stages.track as track_stage
from himpc_cli.backends.base import CommandRejected
from himpc_cli.tracking.loop import MAX_FAULT_STEPS

K = 4
"""Tracking step at which every fault is injected."""
SHORT = ["controller=pinv", "path.duration=6"]


@pytest.fixture(scope="module")
def root(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("faults") / "store"
    smoke_store(path)
    return path


class Counter:
    """Tracking steps seen by the controller wrapper (shared with the other wrappers)."""

    def __init__(self) -> None:
        self.step = -1


class CountingController:
    """The real controller; counts its steps; optionally raises or returns NaN from K."""

    def __init__(self, inner: Any, counter: Counter, mode: str | None) -> None:
        self.inner, self.counter, self.mode = inner, counter, mode

    def __getattr__(self, name: str) -> Any:
        return getattr(self.inner, name)

    def reset(self) -> None:
        self.inner.reset()

    def step(self, state: Any, progress: Any) -> Any:
        self.counter.step += 1
        if self.mode == "raise" and self.counter.step >= K:
            raise RuntimeError("injected solver failure: KKT system singular")
        if self.mode == "interrupt" and self.counter.step >= K:
            raise KeyboardInterrupt
        decision = self.inner.step(state, progress)
        if self.mode == "nan_command" and self.counter.step >= K:
            decision.theta_cmd = np.full_like(decision.theta_cmd, np.nan)
        return decision


class NaNModels:
    """ControlModels whose numeric tip and torque predictions are NaN from step K."""

    def __init__(self, inner: Any, counter: Counter) -> None:
        self.inner, self.counter = inner, counter

    def __getattr__(self, name: str) -> Any:
        return getattr(self.inner, name)

    def _bad(self) -> bool:
        return self.counter.step >= K

    def tip(self, theta: Any) -> Any:
        p, var, jac = self.inner.tip(theta)
        if self._bad():
            return (
                np.full(np.shape(p), np.nan),
                np.full(np.shape(var), np.nan),
                np.full(np.shape(jac), np.nan),
            )
        return p, var, jac

    def tip_numeric(self, theta: Any) -> tuple[np.ndarray, np.ndarray]:
        p, var = self.inner.tip_numeric(theta)
        return (p * np.nan, var * np.nan) if self._bad() else (p, var)

    def torque_numeric(self, theta: Any, theta_dot: Any) -> tuple[np.ndarray, np.ndarray]:
        tau, std = self.inner.torque_numeric(theta, theta_dot)
        return (tau * np.nan, std * np.nan) if self._bad() else (tau, std)


class FaultyBackend:
    """The real backend; from step K it raises (``raise``) or rejects every command that
    is not the last accepted one (``reject``)."""

    def __init__(self, inner: Any, counter: Counter, mode: str) -> None:
        self.inner, self.counter, self.mode = inner, counter, mode
        self.last: np.ndarray | None = None

    def __getattr__(self, name: str) -> Any:
        return getattr(self.inner, name)

    def reset(self) -> Any:
        return self.inner.reset()

    def close(self) -> None:
        self.inner.close()

    def step(self, command: np.ndarray, dt: float) -> Any:
        if self.counter.step >= K:
            if self.mode == "raise":
                raise OSError("injected driver failure: CAN bus timeout")
            if self.mode == "reject" and not np.array_equal(command, self.last):
                raise CommandRejected("injected: velocity beyond the bound")
        obs = self.inner.step(command, dt)
        self.last = np.asarray(command, float).copy()
        return obs


def inject(
    monkeypatch: pytest.MonkeyPatch,
    controller: str | None = None,
    models: bool = False,
    backend: str | None = None,
) -> None:
    counter = Counter()
    real_controller, real_models = track_stage.make_controller, track_stage.control_models
    real_backend = track_stage.make_backend
    monkeypatch.setattr(
        track_stage,
        "make_controller",
        lambda cfg, m: CountingController(real_controller(cfg, m), counter, controller),
    )
    if models:
        monkeypatch.setattr(
            track_stage, "control_models", lambda *a, **k: NaNModels(real_models(*a, **k), counter)
        )
    if backend:
        monkeypatch.setattr(
            track_stage,
            "make_backend",
            lambda *a, **k: FaultyBackend(real_backend(*a, **k), counter, backend),
        )


def events(folder: Path) -> tuple[list[dict[str, Any]], int]:
    """The ``/events`` messages and the number of tracking ``/mpc`` messages."""
    out, n_track = [], 0
    with open(folder / "log.mcap", "rb") as f:
        for _, channel, message in make_reader(f).iter_messages():
            data = json.loads(message.data)
            if channel.topic == "/events":
                out.append(data)
            elif channel.topic == "/mpc" and data["phase"] == "track":
                n_track += 1
    return out, n_track


CASES = {
    # name: (inject kwargs, fault kind, steps logged in the tracking phase)
    "model_nan": (dict(models=True), "nonfinite_model", K + MAX_FAULT_STEPS),
    "solver_raises": (dict(controller="raise"), "controller_error", K),
    "backend_raises": (dict(backend="raise"), "backend_error", K),
    "nan_command": (dict(controller="nan_command"), "nonfinite_command", K + MAX_FAULT_STEPS - 1),
    "rejection_storm": (dict(backend="reject"), "command_rejected", K + MAX_FAULT_STEPS - 1),
}


FAULT_RUNS: dict[str, str] = {}
"""Run id per case, for the compare test (which runs its own if the case did not run)."""
SLOW_CASES = ("nan_command", "rejection_storm")
"""Cases beyond the three the issue names (model NaN, solver, backend): in ``-m slow``."""


@pytest.mark.parametrize(
    "case", [pytest.param(c, marks=pytest.mark.slow) if c in SLOW_CASES else c for c in CASES]
)
def test_fault_is_stored_as_incomplete_run(
    root: Path, monkeypatch: pytest.MonkeyPatch, case: str
) -> None:
    kwargs, kind, n_steps = CASES[case]
    inject(monkeypatch, **kwargs)
    result = himpc("track", *SHORT, f"paths.root={root}", f"seed={len(case)}")
    assert result.exit_code == 0, result.stdout + result.stderr
    assert "Traceback" not in result.stdout + result.stderr
    assert "run incomplete" in result.stdout and "fault" in result.stdout
    folder = root / "runs" / last_line(result)
    FAULT_RUNS[case] = folder.name
    manifest = json.loads((folder / "manifest.json").read_text())
    metrics = json.loads((folder / "metrics.json").read_text())
    assert manifest["completed"] is False and metrics["completed"] is False
    assert manifest["fault"]["kind"] == kind == metrics["fault"]["kind"]
    assert manifest["stop_reason"].startswith("stopped by a fault")
    logged, n_track = events(folder)
    assert n_track == n_steps == metrics["n_steps"]
    faults = [e for e in logged if e["kind"] == "fault"]
    assert faults and faults[-1]["message"].startswith(kind)
    assert not any(e["kind"] in ("finished", "safety_cap") for e in logged)
    if kind in ("nonfinite_model", "nonfinite_command"):
        assert faults[0]["step"] < faults[-1]["step"]  # held first, then stopped
    if kind == "command_rejected":
        assert sum(e["kind"] == "command_rejected" for e in logged) == MAX_FAULT_STEPS
    assert ArtifactCheck.verified(root, folder.name)
    if case == "solver_raises":  # the same command reuses it and says how to rerun it
        monkeypatch.undo()
        again = himpc("track", *SHORT, f"paths.root={root}", f"seed={len(case)}")
        assert again.exit_code == 0 and last_line(again) == folder.name
        assert "stopped by a fault" in again.stdout and "move-aside" in again.stdout
        moved = himpc("store", "move-aside", folder.name, "--root", root)
        assert moved.exit_code == 0, moved.stdout + moved.stderr
        assert not folder.exists() and "moved aside" in moved.stdout


class ArtifactCheck:
    @staticmethod
    def verified(root: Path, run_id: str) -> bool:
        from himpc_cli.store import ArtifactStore

        ArtifactStore(root).verify("runs", run_id)
        return True


def test_ctrl_c_during_track_stores_nothing(root: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    inject(monkeypatch, controller="interrupt")
    before = sorted((root / "runs").iterdir()) if (root / "runs").is_dir() else []
    result = himpc("track", *SHORT, f"paths.root={root}", "seed=77")
    assert result.exit_code == 130
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and "track interrupted" in lines[0] and "not stored" in lines[0]
    after = sorted((root / "runs").iterdir()) if (root / "runs").is_dir() else []
    assert after == before  # no run, no temp folder


def test_compare_flags_fault_runs(root: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from himpc_cli.comparison.gather import gather_ids
    from himpc_cli.comparison.report import runs_table
    from himpc_cli.store import ArtifactStore

    faulty = FAULT_RUNS.get("backend_raises")
    if faulty is None:
        inject(monkeypatch, backend="raise")
        faulty = last_line(himpc("track", *SHORT, f"paths.root={root}", "seed=100"))
    (run,) = gather_ids(ArtifactStore(root), [faulty], [], strict=True)
    step = json.loads((root / "runs" / faulty / "manifest.json").read_text())["fault"]["step"]
    assert f"stopped by a fault at step {step}: backend_error" in run.flags()
    (row,) = runs_table([run]).rows
    assert row[-1].startswith(f"stopped by a fault at step {step}: backend_error")


@pytest.mark.slow
def test_compare_marks_fault_runs(root: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    inject(monkeypatch, controller="raise")
    faulty = last_line(himpc("track", *SHORT, f"paths.root={root}", "seed=100"))
    monkeypatch.undo()
    clean = himpc("track", *SHORT, f"paths.root={root}", "seed=101")
    assert clean.exit_code == 0, clean.stdout + clean.stderr
    result = himpc(
        "compare",
        f"runs=[{faulty},{last_line(clean)}]",
        f"paths.root={root}",
        "evaluate_missing=false",
    )
    assert result.exit_code == 0, result.stdout + result.stderr
    report = (root / "comparisons" / last_line(result) / "report.md").read_text()
    row = next(line for line in report.splitlines() if faulty in line and "|" in line)
    assert "stopped by a fault at step" in row and "controller_error" in row


def test_fault_at_the_first_tracking_step_is_stored(
    root: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A run with no tracking step before the fault: its metrics have no per-axis means
    (null), and the summary must still be written."""
    monkeypatch.setattr(sys.modules[__name__], "K", 0)
    inject(monkeypatch, controller="raise")
    result = himpc("track", *SHORT, f"paths.root={root}", "seed=99")
    assert result.exit_code == 0, result.stdout + result.stderr
    folder = root / "runs" / last_line(result)
    metrics = json.loads((folder / "metrics.json").read_text())
    assert metrics["completed"] is False and metrics["n_steps"] == 0
    assert metrics["fault"]["kind"] == "controller_error"
    assert "–" in (folder / "summary.md").read_text()
