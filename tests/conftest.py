"""Shared fixtures: a temp artifact store, synthetic dataset frames, a CLI runner, and a
fake stage module the CLI bridge can target instead of the real (slow) stage."""

from __future__ import annotations

import sys
import types
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pytest
import typer
from typer.testing import CliRunner

from himpc_cli.store import ArtifactStore

N_MOTORS = 5
AXES = ("x", "y", "z")


def make_frame(n: int = 300, n_motors: int = N_MOTORS, seed: int = 0) -> pd.DataFrame:
    """A synthetic frame with the column contract of a collected dataset."""
    rng = np.random.default_rng(seed)
    data: dict[str, Any] = {"t": np.arange(n) * 0.02}
    data["trajectory"] = (np.arange(n) * 3 // max(n, 1)).astype(np.int64)
    split = np.full(n, "train", dtype=object)
    split[rng.permutation(n)[: int(round(0.3 * n))]] = "test"
    data["split"] = split
    for base in ("theta_cmd", "theta", "theta_dot", "tau", "tau_true"):
        for i in range(n_motors):
            data[f"{base}_{i}"] = rng.normal(scale=10.0, size=n)
    for base in ("p_app", "p", "p_true"):
        for a in AXES:
            data[f"{base}_{a}"] = rng.normal(scale=0.01, size=n)
    return pd.DataFrame(data)


@pytest.fixture
def frame() -> pd.DataFrame:
    return make_frame()


@pytest.fixture
def store(tmp_path: Path) -> ArtifactStore:
    return ArtifactStore(tmp_path / "store")


@pytest.fixture
def runner() -> CliRunner:
    return CliRunner()


class FakeStage:
    """Records the configs it was called with; raises what ``behaviour`` returns."""

    def __init__(self) -> None:
        self.calls: list[dict[str, Any]] = []
        self.behaviour: Callable[[Any], BaseException | None] = lambda cfg: None

    def __call__(self, cfg: Any, store: ArtifactStore | None) -> str:
        from omegaconf import OmegaConf

        self.calls.append({"cfg": OmegaConf.to_container(cfg, resolve=True), "store": store})
        exc = self.behaviour(cfg)
        if exc is not None:
            raise exc
        return f"fake-{cfg.collection.n_samples}-{cfg.seed}"


@pytest.fixture
def fake_stage() -> Iterator[tuple[typer.Typer, FakeStage]]:
    """A typer app whose ``collect`` command runs ``FakeStage`` through the real bridge."""
    from himpc_cli.hydra_bridge import register_stage

    stage = FakeStage()
    module = types.ModuleType("himpc_fake_stage")
    module.run = stage  # type: ignore[attr-defined]
    sys.modules["himpc_fake_stage"] = module
    app = typer.Typer()
    register_stage(app, "collect", "collect", "himpc_fake_stage:run", help="fake collect")

    @app.command("noop")
    def _noop() -> None:  # a second command keeps typer in sub-command mode
        """Nothing."""

    try:
        yield app, stage
    finally:
        sys.modules.pop("himpc_fake_stage", None)
