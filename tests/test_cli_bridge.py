"""The typer/Hydra bridge: overrides, --cfg, bad input, stage errors, multirun."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest
import yaml

from himpc_cli.errors import UserError
from himpc_cli.hydra_bridge import sweep_combinations

BAD_INPUTS = [
    (["foo.bar=1"], "foo.bar"),
    (["collection.foo=1"], "collection.foo"),
    (["+collection.foo=1"], "collection.foo"),
    (["robot=nope"], "robot"),
    (["collection.n_samples=abc"], "collection.n_samples"),
    (["seed=1.5"], "seed"),
    (["collection.n_samples=-5"], "collection.n_samples"),
    (["collection.n_samples=0"], "collection.n_samples"),
    (["noise.tip_position_std=-0.1"], "noise.tip_position_std"),
    (["noise.motor_torque_std=-1"], "noise.motor_torque_std"),
    (["collection.test_fraction=1.5"], "collection.test_fraction"),
    (["backend.time_step=0.01"], "backend.time_step"),
    (["robot.active_motors=[0,7]"], "robot.active_motors"),
    (["robot.link_masses=[1,2]"], "robot.link_masses"),
    (["collection.radii=[0.01,-0.02]"], "collection.radii"),
    (["collection.n_samples=[1"], "collection.n_samples"),
    (["collection.n_samples=1,2"], "collection.n_samples"),
]


@pytest.mark.parametrize(("overrides", "field"), BAD_INPUTS)
def test_bad_input_is_one_line_exit_2(runner, fake_stage, tmp_path, overrides, field):
    app, stage = fake_stage
    result = runner.invoke(app, ["collect", f"paths.root={tmp_path}", *overrides])
    assert result.exit_code == 2, result.output
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ")
    assert field in lines[0]
    assert "Traceback" not in result.stderr + result.stdout
    assert stage.calls == []
    assert not (tmp_path / "hydra").exists()


def test_real_entry_point_bad_input_no_traceback(tmp_path):
    result = subprocess.run(
        [
            sys.executable,
            "-m",
            "himpc_cli.cli",
            "collect",
            "collection.n_samples=-3",
            f"paths.root={tmp_path}",
        ],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert result.returncode == 2
    assert result.stderr.strip() == (
        "error: collection.n_samples: must be a positive integer, got -3"
    )
    assert "Traceback" not in result.stderr


def test_cfg_job_prints_with_override_without_running(runner, fake_stage, tmp_path):
    app, stage = fake_stage
    result = runner.invoke(
        app,
        [
            "collect",
            "--cfg",
            "job",
            "collection.n_samples=7",
            "robot=micro_iges_real",
            f"paths.root={tmp_path}",
        ],
    )
    assert result.exit_code == 0, result.output
    cfg = yaml.safe_load(result.stdout)
    assert cfg["collection"]["n_samples"] == 7
    assert cfg["robot"]["active_motors"] == [1, 2, 3, 4]
    assert cfg["paths"]["root"] == str(tmp_path)
    assert "hydra" not in cfg
    assert stage.calls == []
    assert list(tmp_path.iterdir()) == []


def test_cfg_resolve_and_hydra(runner, fake_stage):
    app, _ = fake_stage
    resolved = yaml.safe_load(runner.invoke(app, ["collect", "--cfg", "job", "--resolve"]).stdout)
    assert resolved["paths"]["root"].endswith("/data") and "${" not in resolved["paths"]["root"]
    hydra_part = yaml.safe_load(runner.invoke(app, ["collect", "--cfg", "hydra"]).stdout)
    assert hydra_part["hydra"]["run"]["dir"].startswith("${paths.root}/hydra/runs/")
    assert hydra_part["hydra"]["sweep"]["subdir"] == "${hydra.job.num}"


def test_single_run_applies_overrides_and_keeps_cwd_clean(
    runner, fake_stage, tmp_path, monkeypatch
):
    app, stage = fake_stage
    work = tmp_path / "cwd"
    work.mkdir()
    monkeypatch.chdir(work)
    root = tmp_path / "root"
    result = runner.invoke(app, ["collect", "seed=3", "collection=smoke", f"paths.root={root}"])
    assert result.exit_code == 0, result.output
    assert len(stage.calls) == 1
    cfg = stage.calls[0]["cfg"]
    assert cfg["seed"] == 3 and cfg["collection"]["n_samples"] == 300
    assert stage.calls[0]["store"].root == root
    assert list(work.iterdir()) == []  # nothing written to the working directory
    assert (root / "hydra" / "runs").is_dir()


def test_user_error_inside_stage_exits_2_one_line(runner, fake_stage, tmp_path):
    app, stage = fake_stage
    stage.behaviour = lambda cfg: UserError("collection circle 1: target unreachable\n(x)")
    result = runner.invoke(app, ["collect", f"paths.root={tmp_path}"])
    assert result.exit_code == 2
    assert result.stderr.strip() == "error: collection circle 1: target unreachable (x)"
    assert "Traceback" not in result.stderr


def test_keyboard_interrupt_exits_130(runner, fake_stage, tmp_path):
    app, stage = fake_stage
    stage.behaviour = lambda cfg: KeyboardInterrupt()
    result = runner.invoke(app, ["collect", f"paths.root={tmp_path}"])
    assert result.exit_code == 130
    assert "interrupted" in result.stderr and len(result.stderr.strip().splitlines()) == 1


def test_multirun_basic_launcher_runs_every_job(runner, fake_stage, tmp_path):
    app, stage = fake_stage
    result = runner.invoke(
        app, ["collect", "-m", "seed=1,2", "collection.n_samples=5", f"paths.root={tmp_path}"]
    )
    assert result.exit_code == 0, result.output
    seen = sorted((c["cfg"]["seed"], c["cfg"]["collection"]["n_samples"]) for c in stage.calls)
    assert seen == [(1, 5), (2, 5)]
    assert "2 of 2 jobs succeeded" in result.stdout
    sweeps = list((tmp_path / "sweeps").iterdir())
    assert len(sweeps) == 1 and sorted(p.name for p in sweeps[0].iterdir() if p.is_dir()) == [
        "0",
        "1",
    ]


def test_multirun_failing_job_reported_rest_continue(runner, fake_stage, tmp_path):
    app, stage = fake_stage
    stage.behaviour = lambda cfg: UserError("boom") if cfg.collection.n_samples == 5 else None
    result = runner.invoke(
        app, ["collect", "--multirun", "collection.n_samples=5,6", f"paths.root={tmp_path}"]
    )
    assert result.exit_code == 2
    assert len(stage.calls) == 2
    assert "error: job 0 (collection.n_samples=5" in result.stderr
    assert "1 of 2 jobs succeeded" in result.stdout
    assert "Traceback" not in result.stderr


def test_multirun_validates_each_combination(runner, fake_stage, tmp_path):
    app, stage = fake_stage
    result = runner.invoke(
        app, ["collect", "-m", "collection.n_samples=5,-1", f"paths.root={tmp_path}"]
    )
    assert result.exit_code == 2
    assert "collection.n_samples=-1" in result.stderr and "positive integer" in result.stderr
    assert stage.calls == []


def test_sweep_combinations():
    combos = sweep_combinations(["seed=1,2", "collection=smoke", "collection.radii=[0.01]"])
    assert combos == [
        ["seed=1", "collection=smoke", "collection.radii=[0.01]"],
        ["seed=2", "collection=smoke", "collection.radii=[0.01]"],
    ]


STAGE_MODULE = textwrap.dedent("""
    import os
    from pathlib import Path

    def run(cfg, store):
        Path(store.root).mkdir(parents=True, exist_ok=True)
        (Path(store.root) / f"job-{cfg.seed}-{os.getpid()}").write_text("ok")
        return f"seed{cfg.seed}"
""")


@pytest.mark.slow
def test_multirun_joblib_launcher(runner, tmp_path, monkeypatch):
    """The joblib launcher runs jobs in worker processes; reports still come back."""
    import typer
    from joblib.externals.loky import get_reusable_executor

    # loky keeps its workers alive between Parallel calls in one process; workers spawned by
    # an earlier in-process sweep do not have this test's module directory on their path
    get_reusable_executor().shutdown(wait=True)

    from himpc_cli.hydra_bridge import register_stage

    pkg = tmp_path / "mods"
    pkg.mkdir()
    (pkg / "himpc_joblib_stage.py").write_text(STAGE_MODULE)
    monkeypatch.syspath_prepend(str(pkg))
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join([str(pkg), os.environ.get("PYTHONPATH", "")]))
    app = typer.Typer()
    register_stage(app, "collect", "collect", "himpc_joblib_stage:run")
    app.command("noop")(lambda: None)
    root = tmp_path / "root"
    result = runner.invoke(
        app,
        [
            "collect",
            "-m",
            "seed=1,2",
            "hydra/launcher=joblib",
            "hydra.launcher.n_jobs=2",
            f"paths.root={root}",
        ],
    )
    assert result.exit_code == 0, result.output + result.stderr
    assert "job 0 (seed=1" in result.stdout and "seed2" in result.stdout
    assert sorted(p.name.split("-")[1] for p in root.glob("job-*")) == ["1", "2"]


def test_help_lists_only_working_commands(runner):
    from himpc_cli.cli import app

    result = runner.invoke(app, ["--help"])
    assert result.exit_code == 0
    names = {c.name for c in app.registered_commands}
    assert names == {
        "collect",
        "import-data",
        "train-bnn",
        "evaluate-model",
        "track",
        "guide",
        "compare",
        "reproduce",
        "emulate",
        "datasets",
        "models",
        "evaluations",
        "runs",
        "comparisons",
        "show",
        "info",
    }
    for name in names:
        assert f"│ {name} " in result.stdout


def test_conf_dir_found_from_package():
    from himpc_cli.config.schema import CONF_DIR

    assert (CONF_DIR / "collect.yaml").is_file()
    assert Path(CONF_DIR).is_absolute()


@pytest.mark.slow
def test_real_collect_multirun_then_reuse(runner, tmp_path):
    """The real stage through the bridge: a 2-job sweep of a tiny collection writes two
    datasets; re-running one job's config reuses its dataset."""
    from himpc_cli.cli import app
    from himpc_cli.store import ArtifactStore

    args = ["collection=smoke", "collection.n_samples=30", f"paths.root={tmp_path}"]
    result = runner.invoke(app, ["collect", "-m", "seed=1,2", *args])
    assert result.exit_code == 0, result.output + result.stderr
    store = ArtifactStore(tmp_path)
    ids = [m["id"] for m in store.list("datasets")]
    assert len(ids) == 2 and all(i in result.stdout for i in ids)
    again = runner.invoke(app, ["collect", "seed=1", *args])
    assert again.exit_code == 0, again.output + again.stderr
    assert "reusing" in again.stdout
    assert len(store.list("datasets")) == 2
    frame, manifest = store.load_dataset("latest")
    assert len(frame) == 30 and manifest["seed"] in (1, 2)
