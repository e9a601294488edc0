"""``himpc compare``: gathering (sweep folder, ids, latest), the tables beside the paper's,
byte-identical re-runs, and bad input (empty folder, mixed robots, corrupted runs)."""

from __future__ import annotations

import csv
import io
import json
import shutil
import stat
from pathlib import Path
from typing import Any

import pytest
from cli_helpers import smoke_store
from figure_checks import assert_figure_pair
from typer.testing import CliRunner, Result

from himpc_cli.cli import app

RUNNER = CliRunner()
TABLES = ("table_I_kinematic", "table_I_dynamic", "table_II_a", "table_II_b", "table_V", "trends")


def himpc(*args: str) -> Result:
    return RUNNER.invoke(app, [str(a) for a in args])


def ok(result: Result) -> str:
    assert result.exit_code == 0, result.stdout + result.stderr
    return result.stdout.strip().splitlines()[-1]


def one_line_error(result: Result, *parts: str) -> str:
    assert result.exit_code == 2, (result.exit_code, result.stdout, result.stderr)
    lines = [line for line in result.stderr.strip().splitlines() if not line.startswith("warning:")]
    assert len(lines) == 1 and lines[0].startswith("error: "), result.stderr
    for part in parts:
        assert part in lines[0], (part, lines[0])
    assert "Traceback" not in result.stdout + result.stderr
    return lines[0]


@pytest.fixture(scope="module")
def sweep(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    """(store root, sweep folder) of a 3-job track sweep on a 4 s circle."""
    root = tmp_path_factory.mktemp("compare") / "store"
    smoke_store(root)
    ok(himpc("evaluate-model", f"paths.root={root}"))
    result = himpc(
        "track",
        "-m",
        "controller=primary,himpc,pinv",
        "path=circle",
        "path.duration=4",
        f"paths.root={root}",
    )
    assert result.exit_code == 0, result.stdout + result.stderr
    assert "3 of 3 jobs succeeded" in result.stdout
    (folder,) = (root / "sweeps").iterdir()
    return root, folder


def run_ids(root: Path) -> list[str]:
    return sorted(p.name for p in (root / "runs").iterdir() if not p.name.startswith("."))


@pytest.mark.slow
def test_sweep_folder(sweep: tuple[Path, Path]) -> None:
    root, folder = sweep
    cmp_id = ok(himpc("compare", f"sweep_dir={folder}", f"paths.root={root}"))
    out = root / "comparisons" / cmp_id
    summary = json.loads((out / "comparison.json").read_text())
    assert sorted(r["id"] for r in summary["runs"]) == run_ids(root)
    assert {r["controller"] for r in summary["runs"]} == {"primary", "himpc", "pinv"}
    for stem in TABLES:
        for ext in ("csv", "md", "tex"):
            assert (out / f"{stem}.{ext}").stat().st_size > 0, (stem, ext)
        rows = list(csv.reader(io.StringIO((out / f"{stem}.csv").read_text())))
        assert len(rows) >= 2 and len({len(r) for r in rows}) == 1, stem
    for stem in ("fig3_paths", "fig7_errors_circle"):
        assert_figure_pair(out, stem)
    # ours beside the paper's: Table II(a) CSV has a paper column, markdown "ours (paper)"
    header = (out / "table_II_a.csv").read_text().splitlines()[0].split(",")
    assert "err_mean_x_mm" in header and "err_mean_x_mm_paper" in header
    md = (out / "table_II_a.md").read_text()
    assert "(0.29)" in md and "(60.00)" in md  # MPC 1 circle: paper mean |e_x|, T
    assert "trends" in (out / "report.md").read_text()
    report = (out / "report.md").read_text()
    for link in ("fig3_paths.png", "fig3_paths.pdf", "table_V.csv"):
        assert f"]({link})" in report
    printed = himpc("compare", f"sweep_dir={folder}", f"paths.root={root}").stdout
    assert "Table II(a)" in printed and "Table V" in printed


@pytest.mark.slow
def test_tables_are_byte_identical(sweep: tuple[Path, Path], tmp_path: Path) -> None:
    root, _ = sweep
    ids = run_ids(root)
    args = ("compare", f"runs=[{','.join(ids)}]", f"paths.root={root}")
    cmp_id = ok(himpc(*args))
    out = root / "comparisons" / cmp_id
    before = {p.name: p.read_bytes() for p in out.iterdir() if p.name != "manifest.json"}
    out.chmod(0o755)
    for p in out.iterdir():
        p.chmod(stat.S_IWUSR | stat.S_IRUSR)
    shutil.rmtree(out)
    assert ok(himpc(*args)) == cmp_id
    after = {p.name: p.read_bytes() for p in out.iterdir() if p.name != "manifest.json"}
    assert before.keys() == after.keys()
    for name in before:
        if not name.endswith(".png"):
            assert before[name] == after[name], name


@pytest.mark.slow
def test_latest_per_controller_and_path(sweep: tuple[Path, Path]) -> None:
    root, _ = sweep
    cmp_id = ok(himpc("compare", f"paths.root={root}"))
    summary = json.loads((root / "comparisons" / cmp_id / "comparison.json").read_text())
    assert sorted(r["id"] for r in summary["runs"]) == run_ids(root)


def test_empty_folder_and_no_runs(tmp_path: Path) -> None:
    (tmp_path / "empty").mkdir()
    one_line_error(
        himpc("compare", f"sweep_dir={tmp_path / 'empty'}", f"paths.root={tmp_path}"),
        "no Hydra job folders",
    )
    one_line_error(himpc("compare", f"paths.root={tmp_path}"), "no runs")
    one_line_error(
        himpc("compare", f"sweep_dir={tmp_path / 'nope'}", f"paths.root={tmp_path}"),
        "no such folder",
    )


def _copy_artifact(root: Path, kind: str, source: str, new_id: str, edit: Any = None) -> Path:
    target = root / kind / new_id
    shutil.copytree(root / kind / source, target)
    target.chmod(0o755)
    for p in target.iterdir():
        p.chmod(0o644)
    manifest = json.loads((target / "manifest.json").read_text())
    manifest["id"] = new_id
    if edit is not None:
        edit(manifest)
    (target / "manifest.json").write_text(json.dumps(manifest))
    return target


def _copy_run(root: Path, source: str, new_id: str) -> Path:
    return _copy_artifact(root, "runs", source, new_id)


def _other_robot_run(root: Path, source: str, robot: str) -> Path:
    """A copy of run ``source`` with its model and dataset, all of robot ``robot``: a
    consistent lineage (``store.lineage`` finds nothing to object)."""
    lineage = json.loads((root / "runs" / source / "manifest.json").read_text())["lineage"]
    ds, md = "ds-0000000other", "md-0000000other"

    def rename(manifest: dict[str, Any]) -> None:
        manifest["robot"]["name"] = robot
        if "dataset" in manifest.get("lineage", {}):
            manifest["lineage"]["dataset"] = ds
        if "model" in manifest.get("lineage", {}):
            manifest["lineage"]["model"] = md
        if "dataset" in manifest.get("config", {}):
            manifest["config"]["dataset"] = ds

    _copy_artifact(root, "datasets", lineage["dataset"], ds, rename)
    _copy_artifact(root, "models", lineage["model"], md, rename)
    return _copy_artifact(root, "runs", source, "run-0000000other", rename)


@pytest.mark.slow
def test_mixed_robots_and_corrupted_runs(sweep: tuple[Path, Path], tmp_path: Path) -> None:
    src_root, _ = sweep
    root = tmp_path / "store"
    shutil.copytree(src_root, root, ignore=shutil.ignore_patterns("sweeps", "comparisons"))
    ids = run_ids(root)
    other = _other_robot_run(root, ids[0], "micro_iges_real")
    one_line_error(
        himpc("compare", f"runs=[{ids[0]},{other.name}]", f"paths.root={root}"),
        "different robots",
        "micro_iges_real",
    )
    forged = _copy_run(root, ids[0], "run-000000forged")  # robot edited, not its model's
    manifest = json.loads((forged / "manifest.json").read_text())
    manifest["robot"]["name"] = "micro_iges_real"
    (forged / "manifest.json").write_text(json.dumps(manifest))
    skipped = himpc("compare", f"runs=[{ids[0]},{ids[1]},{forged.name}]", f"paths.root={root}")
    ok(skipped)
    assert "forged or inconsistent lineage" in skipped.stderr and forged.name in skipped.stderr
    one_line_error(
        himpc("compare", f"runs=[{ids[0]},{forged.name}]", "strict=true", f"paths.root={root}"),
        forged.name,
        "forged or inconsistent lineage",
    )
    bad = _copy_run(root, ids[1], "run-00000000corrupt")
    (bad / "metrics.json").write_text("{}")
    result = himpc("compare", f"runs=[{ids[0]},{ids[1]},{bad.name}]", f"paths.root={root}")
    ok(result)
    assert "warning: skipped" in result.stderr and bad.name in result.stderr
    one_line_error(himpc("compare", f"runs=[{bad.name}]", f"paths.root={root}"), bad.name)
    one_line_error(
        himpc("compare", f"runs=[{ids[0]},{bad.name}]", "strict=true", f"paths.root={root}"),
        bad.name,
    )


@pytest.mark.parametrize(
    "launcher", ["joblib", pytest.param("submitit_local", marks=pytest.mark.slow)]
)
@pytest.mark.slow
def test_parallel_launchers_and_compare(sweep: tuple[Path, Path], launcher: str) -> None:
    root, _ = sweep
    before = set((root / "sweeps").iterdir())
    result = himpc(
        "track",
        "-m",
        f"hydra/launcher={launcher}",
        "controller=primary,pinv",
        "path=circle",
        "path.duration=3",
        f"paths.root={root}",
    )
    assert result.exit_code == 0, result.stdout + result.stderr
    assert "2 of 2 jobs succeeded" in result.stdout
    (folder,) = set((root / "sweeps").iterdir()) - before
    cmp_id = ok(himpc("compare", f"sweep_dir={folder}", f"paths.root={root}"))
    summary = json.loads((root / "comparisons" / cmp_id / "comparison.json").read_text())
    assert sorted(r["controller"] for r in summary["runs"]) == ["pinv", "primary"]
    assert {r["path"]["duration"] for r in summary["runs"]} == {3.0}


@pytest.mark.slow
def test_optuna_sweeper_receives_the_mean_error(sweep: tuple[Path, Path]) -> None:
    import yaml

    root, _ = sweep
    before = set((root / "sweeps").iterdir())
    result = himpc(
        "track",
        "-m",
        "+sweep=optuna_weights",
        "hydra.sweeper.n_trials=2",
        "path.duration=3",
        f"paths.root={root}",
    )
    assert result.exit_code == 0, result.stdout + result.stderr
    (folder,) = set((root / "sweeps").iterdir()) - before
    best = yaml.safe_load((folder / "optimization_results.yaml").read_text())
    values = [
        float(line.rsplit(": ", 1)[1])
        for line in result.stdout.splitlines()
        if line.startswith("job ")
    ]
    assert len(values) == 2 and best["best_value"] == pytest.approx(min(values))
    assert set(best["best_params"]) == {
        "controller.primary.weights.scaling",
        "controller.primary.weights.velocity",
        "controller.primary.weights.torque",
    }


@pytest.mark.slow
def test_optuna_sweep_of_failing_jobs_ends_cleanly(sweep: tuple[Path, Path]) -> None:
    import yaml

    from himpc_cli.stages.track import FAILED_RESULT

    root, _ = sweep
    before = set((root / "sweeps").iterdir())
    # every trial fails before running (unreachable path): each returns FAILED_RESULT, so
    # the sweeper finishes (no "No trials are completed yet" traceback), the CLI exits 2
    result = himpc(
        "track",
        "-m",
        "+sweep=optuna_weights",
        "hydra.sweeper.n_trials=2",
        "path.size=0.05",
        f"paths.root={root}",
    )
    assert result.exit_code == 2, result.stdout + result.stderr
    assert "Traceback" not in result.stdout + result.stderr
    assert "0 of 2 jobs succeeded" in result.stdout
    (folder,) = set((root / "sweeps").iterdir()) - before
    best = yaml.safe_load((folder / "optimization_results.yaml").read_text())
    assert best["best_value"] == FAILED_RESULT


def test_failed_result_of_each_stage() -> None:
    from himpc_cli.hydra_bridge import StageSpec, failed_result

    assert failed_result(StageSpec("track", "track", "himpc_cli.stages.track:run_track")) == 1e9
    assert (
        failed_result(StageSpec("compare", "compare", "himpc_cli.stages.compare:run_compare"))
        is None
    )
