"""Reuse is a lookup: ``evaluate-model``, ``train-bnn`` and ``track`` asked for an
artifact that exists find it before computing anything, say "exists: reused (nothing
computed)", write nothing, and do the same on a read-only store (``chmod -R a-w``:
refused for every user, root included, by the stages' write probe)."""

from __future__ import annotations

import hashlib
import subprocess
from collections.abc import Iterator
from pathlib import Path

import pytest
from cli_helpers import assert_user_error, himpc, last_line, smoke_store

from himpc_cli.stages import evaluate_model, track, train_bnn

FAST = ["heldout.trajectory=null", "selfmotion.enabled=false", "gp.enabled=false"]
"""Table I and the calibration only: the cheapest evaluation."""
TRACK = ["path.duration=6"]
"""The short circle of the track tests."""


def tree(root: Path) -> dict[str, str]:
    """Every path under ``root`` with the sha256 of the files (folders: '')."""
    return {
        str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest() if p.is_file() else ""
        for p in root.rglob("*")
    }


@pytest.fixture(scope="module")
def evaluated(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, str]:
    """A smoke store (dataset, model) with one FAST evaluation and one short run; its
    root and the evaluation id."""
    root = tmp_path_factory.mktemp("reuse") / "store"
    smoke_store(root)
    first = himpc("evaluate-model", *FAST, f"paths.root={root}")
    assert first.exit_code == 0, first.stdout + first.stderr
    assert "evaluation written to" in first.stdout and "reused" not in first.stdout
    run = himpc("track", *TRACK, f"paths.root={root}")
    assert run.exit_code == 0, run.stdout + run.stderr
    return root, last_line(first)


@pytest.fixture
def no_compute(monkeypatch: pytest.MonkeyPatch) -> None:
    """evaluate-model and train-bnn fail the test if they start computing."""

    def fail(*args: object, **kwargs: object) -> None:
        raise AssertionError("the stage computed before looking the artifact up")

    monkeypatch.setattr(evaluate_model, "_table_i", fail)
    monkeypatch.setattr(train_bnn, "train_bnn_group", fail)
    monkeypatch.setattr(track, "control_models", fail)
    monkeypatch.setattr(track, "run_track_loop", fail)


@pytest.fixture
def read_only(evaluated: tuple[Path, str]) -> Iterator[tuple[Path, str]]:
    root = evaluated[0]
    subprocess.run(["chmod", "-R", "a-w", str(root)], check=True)
    try:
        yield evaluated
    finally:
        subprocess.run(["chmod", "-R", "u+w", str(root)], check=True)


def test_evaluate_model_again_is_a_lookup(evaluated: tuple[Path, str], no_compute: None) -> None:
    root, eval_id = evaluated
    before = tree(root)
    again = himpc("evaluate-model", *FAST, f"paths.root={root}")
    assert again.exit_code == 0, again.stdout + again.stderr
    assert last_line(again) == eval_id
    assert (
        f"evaluation {eval_id} exists: reused (nothing computed): {root / 'evaluations' / eval_id}"
    ) in again.stdout
    assert "evaluation written" not in again.stdout
    assert "Calibration targets" in again.stdout  # the stored targets table, printed
    assert {k: v for k, v in tree(root).items() if not k.startswith("hydra")} == {
        k: v for k, v in before.items() if not k.startswith("hydra")
    }


def test_reuse_on_a_read_only_store(read_only: tuple[Path, str], no_compute: None) -> None:
    root, eval_id = read_only
    before = tree(root)
    again = himpc("evaluate-model", *FAST, f"paths.root={root}")
    assert again.exit_code == 0, again.stdout + again.stderr
    assert last_line(again) == eval_id and "exists: reused (nothing computed)" in again.stdout
    model = himpc("train-bnn", "bnn=smoke", f"paths.root={root}")
    assert model.exit_code == 0, model.stdout + model.stderr
    assert f"model {last_line(model)} exists: reused (nothing computed)" in model.stdout
    run = himpc("track", *TRACK, f"paths.root={root}")
    assert run.exit_code == 0, run.stdout + run.stderr
    assert f"run {last_line(run)} exists: reused (nothing computed)" in run.stdout
    assert tree(root) == before  # nothing written, no Hydra record either


def test_new_evaluation_on_a_read_only_store_is_refused_before_computing(
    read_only: tuple[Path, str], no_compute: None
) -> None:
    root, _ = read_only
    refused = himpc(
        "evaluate-model",
        "heldout.trajectory=null",
        "selfmotion.enabled=false",
        "gp.enabled=true",
        f"paths.root={root}",
    )
    assert_user_error(refused, "cannot write evaluations", str(root))
