"""``himpc guide``: uncertainty-guided data rounds.

Fast: the centres of a synthetic σ_P series, the excitation plan within the bounds and
around its centres, the merge of datasets, bad input (exit 2, one line, nothing stored).
Slow (one smoke store per module: ``collect collection=smoke``, ``train-bnn bnn=smoke``):
one round end to end on a 6 s circle — the table, the lineage of the new and the merged
dataset and of the retrained model, the new samples near the run's high-σ_P postures,
reuse — and the dry run on the hardware backend, which moves and stores nothing.
"""

from __future__ import annotations

import csv
import io
import json
import shutil
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from cli_helpers import assert_user_error, himpc, last_line, smoke_store

from himpc_cli.collection.circles import Segment
from himpc_cli.collection.guided import (
    Centres,
    GuidedPlan,
    check_torques,
    pick_centres,
    plan_guided,
)
from himpc_cli.comparison.runlog import read_track_series
from himpc_cli.config.guide import GuideConfig
from himpc_cli.control.models import Bounds
from himpc_cli.errors import UserError
from himpc_cli.robot.config import RobotConfig
from himpc_cli.robot.model import RobotModel
from himpc_cli.store import ArtifactStore
from himpc_cli.store.datasets import combine_frames

SMOKE = ["guide=smoke", "path.duration=6", "run.settle_time=1.0"]
"""One round of 120 samples around 3 centres, on a 6 s circle (the track tests' run)."""


def _listing(root: Path) -> list[str]:
    return sorted(str(p.relative_to(root)) for p in root.rglob("*") if "hydra" not in p.parts)


# ------------------------------------------------------------------------------ fast
def test_centres_are_the_peaks_of_the_high_sigma_stretches() -> None:
    t = np.linspace(0.0, 10.0, 201)
    bump = np.exp(-(((t - 2.0) / 0.3) ** 2)) + 0.8 * np.exp(-(((t - 7.0) / 0.3) ** 2))
    sigma = np.column_stack([1e-4 + 1e-3 * bump, np.full_like(t, 1e-5), np.zeros_like(t)])
    theta = np.column_stack([t, -t, t**2, np.sin(t), np.cos(t)])
    centres = pick_centres(t, theta, sigma, share=0.1, count=2)
    assert np.allclose(centres.t, [2.0, 7.0])
    assert np.allclose(centres.theta, theta[centres.steps])
    norm = np.linalg.norm(sigma, axis=1)
    assert centres.threshold == pytest.approx(np.sort(norm)[-21])
    assert np.all(centres.sigma >= centres.threshold)
    # one stretch holds the whole share: its peak, then the share's step farthest from it
    single = np.column_stack([1e-4 + 1e-3 * np.exp(-(((t - 5.0) / 0.3) ** 2)), 0 * t, 0 * t])
    one = pick_centres(t, theta, single, share=0.05, count=3)
    assert one.steps.tolist() == [95, 100, 105]
    # the centres keep half the even spacing: not the neighbours of the peak
    wide = pick_centres(t, theta, single, share=1.0, count=4)
    assert 100 in wide.steps and np.all(np.diff(wide.steps) >= 201 // 8)
    with pytest.raises(UserError, match="guide.centres"):
        pick_centres(t[:2], theta[:2], sigma[:2], share=0.5, count=3)


def test_plan_stays_within_bounds_and_near_its_centres() -> None:
    robot = RobotModel(RobotConfig())
    cfg = GuideConfig(samples_per_round=90, centres=3, amplitude=0.3)
    theta = np.array([[40.0, 5.0, -4.0, 20.0, 3.0], [-60.0, -8.0, 6.0, -10.0, -5.0]])
    theta = np.vstack([theta, [100.0, 2.0, 8.0, 30.0, -2.0]])
    centres = Centres(np.arange(3), np.array([1.0, 2.0, 3.0]), theta, np.ones(3), 0.5)
    scale = np.array([60.0, 6.0, 6.0, 20.0, 5.0])
    plan = plan_guided(robot, centres, scale, cfg, first_trajectory=7, seed=0, round_index=1)
    recorded = [(s, p) for s, p in zip(plan.segments, plan.plans, strict=True) if s.recorded]
    assert [s.trajectory for s, _ in recorded] == [7, 8, 9]
    assert plan.counts == [30, 30, 30]
    commands = np.vstack(plan.plans)
    assert np.all(np.abs(commands) <= robot.position_bounds)
    speeds = np.abs(np.diff(np.vstack([np.zeros(5), commands]), axis=0)) / cfg.sample_period
    assert np.all(speeds <= robot.velocity_bounds)
    fk = robot.approx.casadi_functions[0]
    for (_, postures), centre in zip(recorded, theta, strict=True):
        offset = np.abs(postures - centre) / scale
        assert 0.05 < offset.max() < 4 * cfg.amplitude  # it moves, but stays around θ_c
        tips = np.array([np.asarray(fk(q)).ravel() for q in postures])
        assert np.linalg.norm(tips - np.asarray(fk(centre)).ravel(), axis=1).max() > 1e-5
    again = plan_guided(robot, centres, scale, cfg, first_trajectory=7, seed=0, round_index=1)
    assert all(np.array_equal(a, b) for a, b in zip(plan.plans, again.plans, strict=True))
    other = plan_guided(robot, centres, scale, cfg, first_trajectory=7, seed=0, round_index=2)
    assert not np.array_equal(plan.plans[1], other.plans[1])


class _Torques:
    """Γ̃ = g θ̇ and σ_τ = 1 N·m for every motor (the three members ``check_torques`` reads)."""

    def __init__(self, gain: float) -> None:
        self.n = 5
        self.bounds = Bounds(np.ones(5), np.ones(5), np.full(5, 10.0))
        self.gain = gain

    def torque_numeric(self, theta: np.ndarray, rate: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return self.gain * rate, np.ones(5)


def test_torque_check_uses_the_capped_tightening_from_the_first_centre() -> None:
    fast = np.array([[0.0] * 5, [50.0, 0, 0, 0, 0]])  # the way from home: 500 rad/s
    slow = np.array([[50.0, 0, 0, 0, 0], [50.1, 0, 0, 0, 0], [50.2, 0, 0, 0, 0]])
    segments = [Segment(n, np.zeros((2, 3)), r, -1) for n, r in (("home", False), ("c 0", True))]
    plan = GuidedPlan(segments, [fast, slow], [3])
    # θ̇ = 1 rad/s: |Γ̃| = 4 with gain 4; 3σ_τ = 3 (uncapped) or κτ_M = 1 (κ = 0.1)
    assert check_torques(_Torques(4.0), plan, 0.1, 3.0, None) == pytest.approx(0.7)
    assert check_torques(_Torques(4.0), plan, 0.1, 3.0, 0.1) == pytest.approx(0.5)
    with pytest.raises(UserError, match="guide: c 0, step 1: motor 0"):
        check_torques(_Torques(8.0), plan, 0.1, 3.0, None)


def test_combine_frames_keeps_rows_and_refuses_other_columns() -> None:
    a = pd.DataFrame({"t": [0.0, 1.0], "x": [1.0, 2.0]})
    b = pd.DataFrame({"t": [5.0], "x": [3.0]})
    merged = combine_frames({"ds-a": a, "ds-b": b})
    assert merged["x"].tolist() == [1.0, 2.0, 3.0]
    assert merged.index.tolist() == [0, 1, 2]
    with pytest.raises(UserError, match="dataset ds-c"):
        combine_frames({"ds-a": a, "ds-c": b.rename(columns={"x": "y"})})


@pytest.mark.parametrize(
    ("overrides", "parts"),
    [
        (["model=md-000000000000"], ["md-000000000000"]),
        (["guide.rounds=0"], ["guide.rounds"]),
        (["guide.share=0"], ["guide.share"]),
        (["guide.run=run-abc"], ["guide.run", "dry_run"]),
        (["guide.samples_per_round=5", "guide.centres=4"], ["guide.samples_per_round"]),
    ],
)
def test_bad_input_is_one_line_error(
    tmp_path: Path, overrides: list[str], parts: list[str]
) -> None:
    root = tmp_path / "store"
    result = himpc("guide", f"paths.root={root}", *overrides)
    assert_user_error(result, *parts)
    assert not root.exists() or not _listing(root)


# ------------------------------------------------------------------------------ slow
@pytest.fixture(scope="module")
def guided(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, str]:
    root = tmp_path_factory.mktemp("guide") / "store"
    smoke_store(root)
    (model,) = [p.name for p in (root / "models").iterdir()]
    result = himpc("guide", *SMOKE, f"model={model}", f"paths.root={root}")
    assert result.exit_code == 0, result.stdout + result.stderr
    return root, last_line(result)


def _manifest(root: Path, kind: str, artifact_id: str) -> dict:
    return json.loads((root / kind / artifact_id / "manifest.json").read_text())


@pytest.mark.slow
def test_one_round_end_to_end(guided: tuple[Path, str]) -> None:
    root, guide_id = guided
    folder = root / "guides" / guide_id
    rows = list(csv.DictReader(io.StringIO((folder / "rounds.csv").read_text())))
    assert [r["round"] for r in rows] == ["0", "1"]
    start, after = rows
    assert start["new samples"] == "0" and after["new samples"] == "120"
    assert int(after["samples"]) == int(start["samples"]) + 120
    for row in rows:
        for key in ("mean |e| x [mm]", "max ‖e‖ [mm]", "mean ‖σ_P‖ [mm]", "max ‖σ_P‖ [mm]"):
            assert np.isfinite(float(row[key])), (key, row)
        assert float(row["max ‖σ_P‖ [mm]"]) >= float(row["mean ‖σ_P‖ [mm]"])
    assert "| round |" in (folder / "rounds.md").read_text()

    # lineage: run 0 → new dataset (run, parent) → merged (parent, new) → model → run 1
    model = _manifest(root, "models", after["model"])
    merged_id = model["lineage"]["dataset"]
    assert merged_id == after["dataset"]
    merged = _manifest(root, "datasets", merged_id)
    parent_id, new_id = merged["lineage"]["dataset"]
    assert parent_id == start["dataset"]
    new = _manifest(root, "datasets", new_id)
    assert new["lineage"] == {"runs": start["run"], "dataset": parent_id}
    assert merged["n_samples"] == _manifest(root, "datasets", parent_id)["n_samples"] + 120
    assert model["config"]["bnn"] == _manifest(root, "models", start["model"])["config"]["bnn"]
    assert _manifest(root, "runs", after["run"])["lineage"]["model"] == after["model"]
    guide = _manifest(root, "guides", guide_id)
    assert guide["lineage"]["runs"] == [start["run"], after["run"]]
    check = himpc("store", "verify", "--root", root)
    assert check.exit_code == 0, check.stdout + check.stderr

    # the new samples sit around the run's high-σ_P postures, nearer than the old data
    store = ArtifactStore(root)
    samples, _ = store.load_dataset(new_id)
    parent, _ = store.load_dataset(parent_id)
    cols = [f"theta_{i}" for i in range(5)]
    scale = np.asarray(new["scale_rad"])
    centres = np.asarray(new["centres"]["theta"])
    first = int(parent["trajectory"].max()) + 1
    for k, centre in enumerate(centres):
        theta = samples.loc[samples["trajectory"] == first + k, cols].to_numpy()
        assert len(theta) == new["centres"]["samples"][k]
        mine = np.abs(theta - centre) / scale
        assert np.median(mine.max(axis=1)) < 1.5, k
        old = np.abs(parent[cols].to_numpy() - centre) / scale
        assert np.median(mine.max(axis=1)) < np.median(old.max(axis=1))
    run = store.read_file("runs", start["run"], "log.mcap", store.verify("runs", start["run"]))
    sigma = np.linalg.norm(read_track_series(run).pred_sigma, axis=1) * 1e3
    assert np.min(new["centres"]["sigma_p_mm"]) >= np.median(sigma[np.isfinite(sigma)])


@pytest.mark.slow
def test_rerun_is_reused(guided: tuple[Path, str]) -> None:
    root, guide_id = guided
    before = _listing(root)
    model = _manifest(root, "guides", guide_id)["config"]["model"]
    result = himpc("guide", *SMOKE, f"model={model}", f"paths.root={root}")
    assert result.exit_code == 0, result.stdout + result.stderr
    assert f"guide {guide_id} exists: reused (nothing computed)" in result.stdout
    assert last_line(result) == guide_id
    assert _listing(root) == before


@pytest.mark.slow
def test_hardware_dry_run_lists_postures_and_stores_nothing(guided: tuple[Path, str]) -> None:
    root, guide_id = guided
    rows = list(
        csv.DictReader(io.StringIO((root / "guides" / guide_id / "rounds.csv").read_text()))
    )
    before = _listing(root)
    result = himpc(
        "guide",
        *SMOKE,
        "backend=hardware",
        "guide.dry_run=true",
        f"guide.run={rows[0]['run']}",
        f"model={rows[0]['model']}",
        f"paths.root={root}",
    )
    assert result.exit_code == 0, result.stdout + result.stderr
    out = result.stdout
    assert "dry run: nothing moved, nothing stored" in out
    assert "min(3σ_τ, κτ_M) ≤ τ_M (largest share" in out
    assert out.count("| ") >= 3 and "‖σ_P‖ [mm]" in out
    assert _listing(root) == before
    assert not (root / "logs").exists()
    # without a stored run of these settings: a one-line error
    missing = himpc(
        "guide",
        *SMOKE,
        "guide.dry_run=true",
        "seed=5",
        f"model={rows[0]['model']}",
        f"paths.root={root}",
    )
    assert_user_error(missing, "guide.dry_run", "no stored run")
    # a run of another model
    other = himpc(
        "guide",
        *SMOKE,
        "guide.dry_run=true",
        f"guide.run={rows[1]['run']}",
        f"model={rows[0]['model']}",
        f"paths.root={root}",
    )
    assert_user_error(other, "guide.run", rows[1]["model"])


@pytest.mark.slow
def test_rounds_are_reproducible_in_another_store(guided: tuple[Path, str], tmp_path: Path) -> None:
    """The same starting model in a fresh store: the same guide id and table, the same
    new samples."""
    root, guide_id = guided
    copy = tmp_path / "store"
    model = _manifest(root, "guides", guide_id)["config"]["model"]
    shutil.copytree(root / "models" / model, copy / "models" / model)
    dataset = _manifest(root, "models", model)["lineage"]["dataset"]
    shutil.copytree(root / "datasets" / dataset, copy / "datasets" / dataset)
    result = himpc("guide", *SMOKE, f"model={model}", f"paths.root={copy}")
    assert result.exit_code == 0, result.stdout + result.stderr
    assert last_line(result) == guide_id
    for name in ("rounds.csv", "centres.csv"):
        assert (copy / "guides" / guide_id / name).read_bytes() == (
            root / "guides" / guide_id / name
        ).read_bytes()
    rows = list(
        csv.DictReader(io.StringIO((root / "guides" / guide_id / "rounds.csv").read_text()))
    )
    new_id = _manifest(root, "datasets", rows[1]["dataset"])["lineage"]["dataset"][1]
    assert (copy / "datasets" / new_id / "samples.npz").read_bytes() == (
        root / "datasets" / new_id / "samples.npz"
    ).read_bytes()
