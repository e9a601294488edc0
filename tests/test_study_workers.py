"""``reproduce workers=N``: the calls after train-bnn side by side in spawned workers
(``stages/study_workers.py``) give the study the artifacts of one call after another."""

from __future__ import annotations

import csv
import io
import json
import shutil
from collections.abc import Iterable
from pathlib import Path

import pytest
from typer.testing import CliRunner

from himpc_cli.cli import app
from himpc_cli.stages import study_workers
from himpc_cli.stages.study_workers import worker_count


def test_worker_count(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(study_workers, "available_cpus", lambda: 4)
    assert worker_count(0, 10, in_multirun=False) == 4  # one per CPU
    assert worker_count(0, 3, in_multirun=False) == 3  # at most one per call
    assert worker_count(0, 10, in_multirun=True) == 1  # a multirun job: in turn
    assert worker_count(1, 10, in_multirun=False) == 1
    assert worker_count(6, 10, in_multirun=True) == 6  # set explicitly: as asked
    assert worker_count(2, 0, in_multirun=False) == 1


def test_bad_workers_value() -> None:
    result = CliRunner().invoke(app, ["reproduce", "workers=-1"])
    assert result.exit_code == 2 and "workers: must be >= 0" in result.stderr


def _study(root: Path, workers: int) -> dict:
    result = CliRunner().invoke(
        app, ["reproduce", "experiment=smoke", f"workers={workers}", f"paths.root={root}"]
    )
    assert result.exit_code == 0, result.stdout + result.stderr
    return json.loads((root / "results" / "smoke" / "study.json").read_text())


@pytest.mark.slow
@pytest.mark.timeout(1800)
def test_side_by_side_equals_one_after_another(tmp_path: Path) -> None:
    """The smoke study with 1 worker, then again with 2 in a store holding only the
    first's dataset and model (so evaluate-model and the track runs are computed again,
    side by side): the same ids and comparison report, the same Table II rows byte for
    byte and the same evaluation tables to 1e-6 (a worker's single BLAS thread moves
    the GP baseline's low bits)."""
    in_turn = _study(tmp_path / "a", 1)
    for kind in ("datasets", "models"):
        shutil.copytree(tmp_path / "a" / kind, tmp_path / "b" / kind)
    side = _study(tmp_path / "b", 2)
    for key in ("dataset", "model", "evaluation", "runs", "comparison"):
        assert side[key] == in_turn[key], key
    for kind, artifact, name in [
        *[("runs", run, "table_II.csv") for run in in_turn["runs"].values()],
        ("comparisons", in_turn["comparison"], "report.md"),
    ]:
        a = (tmp_path / "a" / kind / artifact / name).read_bytes()
        b = (tmp_path / "b" / kind / artifact / name).read_bytes()
        assert a == b, (kind, artifact, name)
    folders = [tmp_path / root / "evaluations" / in_turn["evaluation"] for root in ("a", "b")]
    tables = sorted(p.name for p in folders[0].glob("*.csv"))
    assert tables == sorted(p.name for p in folders[1].glob("*.csv")) and tables
    for name in tables:
        a, b = (_untimed(csv.reader(io.StringIO((f / name).read_text()))) for f in folders)
        assert _close(a, b), f"evaluation table {name} differs beyond 1e-6"


def _untimed(reader: Iterable[list[str]]) -> list[list[str]]:
    """The CSV rows without wall-time columns (header ``training [s]``, e.g. the model
    card's), which differ between any two runs."""
    rows = list(reader)
    keep = [i for i, head in enumerate(rows[0] if rows else []) if "training [s]" not in head]
    return [[row[i] for i in keep if i < len(row)] for row in rows]


def _close(a: object, b: object, rel: float = 1e-6) -> bool:
    """``a`` and ``b`` (nested lists / dicts of CSV cells or JSON values) equal, numbers
    (also numeric strings) to ``rel`` relative."""
    if isinstance(a, dict) and isinstance(b, dict):
        return a.keys() == b.keys() and all(_close(a[k], b[k], rel) for k in a)
    if isinstance(a, list) and isinstance(b, list):
        return len(a) == len(b) and all(_close(x, y, rel) for x, y in zip(a, b, strict=True))
    try:
        return float(a) == pytest.approx(float(b), rel=rel, abs=1e-15, nan_ok=True)
    except (TypeError, ValueError):
        return a == b
