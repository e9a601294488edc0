"""Multi-seed studies (``experiment.seeds``): the seed list composes into distinct
artifacts, the cross-seed tables from hand-made per-seed data (exact numbers), the
launch and a failing seed (the launcher replaced by a fake), bad seed lists, and a
2-seed smoke study end to end (slow)."""

from __future__ import annotations

import csv
import io
import json
import math
from pathlib import Path
from typing import Any

import pytest
from typer.testing import CliRunner

from himpc_cli.cli import app
from himpc_cli.comparison import seeds as across
from himpc_cli.comparison.seeds import SeedResult, StudyRun
from himpc_cli.errors import UserError
from himpc_cli.store import ArtifactStore, content_id


# --------------------------------------------------------------------------- composition
def _study_ids(
    exp: Any, seed: int | None, root: str, tracks: int = 0
) -> tuple[str, str, list[str]]:
    """(dataset, model, run ids) a study of ``exp`` at ``seed`` would make, from the
    composed configs alone (the stages' own id functions; nothing runs); the runs of the
    first path's first ``tracks`` controllers (composing is ~0.25 s a config)."""
    from himpc_cli.stages.reproduce import compose_stage, seed_overrides, track_overrides
    from himpc_cli.stages.track import run_identity_for
    from himpc_cli.stages.train_bnn import model_identity
    from himpc_cli.store.datasets import dataset_id_for

    paths = [f"paths.root={root}"]
    collect = compose_stage("collect", [*exp.collect, *seed_overrides(seed), *paths])
    dataset = dataset_id_for(collect)
    train = compose_stage(
        "train_bnn", [*exp.train_bnn, f"dataset={dataset}", *seed_overrides(seed), *paths]
    )
    model = content_id("models", model_identity(train, dataset))
    runs = []
    for path in exp.tracks[:1]:
        for controller in exp.controllers[:tracks]:
            track = compose_stage(
                "track", [*track_overrides(exp, path, controller, model, seed), *paths]
            )
            assert track.seed == (0 if seed is None else seed)
            runs.append(content_id("runs", run_identity_for(track, model)))
    return dataset, model, runs


def test_seed_list_composes_into_distinct_artifacts(tmp_path: Path) -> None:
    from himpc_cli.hydra_bridge import compose_config, split_hydra
    from himpc_cli.stages.reproduce import results_folder

    job, _ = split_hydra(
        compose_config("reproduce", ["experiment=seeds", f"paths.root={tmp_path}"])
    )
    exp = job.experiment
    assert list(exp.seeds) == [0, 1, 2, 3, 4] and exp.name == "seeds"
    assert len(exp.tracks) * len(exp.controllers) == 9
    ids = {
        seed: _study_ids(exp, seed, str(tmp_path), tracks=3 if seed < 2 else 0)
        for seed in exp.seeds
    }
    datasets = [d for d, _, _ in ids.values()]
    models = [m for _, m, _ in ids.values()]
    runs = [r for _, _, rs in ids.values() for r in rs]
    assert len(set(datasets)) == 5 and len(set(models)) == 5
    assert len(runs) == 6 and len(set(runs)) == 6
    # seed 0 is the stages' default seed: the same artifacts as the one-seed default study
    default = _study_ids(exp, None, str(tmp_path), tracks=1)
    assert default[:2] == ids[0][:2] and default[2][0] == ids[0][2][0]
    # each seed job of the sweep gets its own results folder
    from himpc_cli.hydra_bridge import sweep_combinations
    from himpc_cli.stages.reproduce_seeds import sweep_command

    argv, launcher = sweep_command(["experiment=seeds"], [], list(exp.seeds), str(tmp_path))
    assert launcher == "joblib" and "--multirun" in argv
    combos = sweep_combinations(argv[argv.index("--multirun") + 1 :])
    assert len(combos) == 5
    folders = set()
    for combo in combos:
        seed_job, _ = split_hydra(compose_config("reproduce", combo))
        assert len(seed_job.experiment.seeds) == 1
        folders.add(results_folder(seed_job, ArtifactStore(tmp_path)))
    assert folders == {tmp_path / "results" / "seeds" / f"seed-{s}" for s in range(5)}


def test_sweep_command_keeps_the_users_launcher_and_search_path(tmp_path: Path) -> None:
    from himpc_cli.stages.reproduce_seeds import job_environment, sweep_command

    task = ["experiment=smoke", "experiment.seeds=[3,4]", "paths.root=/elsewhere", "results_dir=/r"]
    hydra = [
        "hydra/launcher=submitit_slurm",
        "hydra.launcher.timeout_min=5",
        "hydra.run.dir=/tmp/staging/record",
        "hydra.searchpath=[file:///u]",
        "hydra.mode=RUN",
    ]
    argv, launcher = sweep_command(task, hydra, [3, 4], str(tmp_path))
    assert launcher == "submitit_slurm"
    rest = argv[argv.index("--multirun") + 1 :]
    assert rest == [
        "experiment=smoke",
        "results_dir=/r",
        f"paths.root={tmp_path}",
        "experiment.seeds=[3],[4]",
        "hydra/launcher=submitit_slurm",
        "hydra.launcher.timeout_min=5",
        "hydra.searchpath=[file:///u]",
    ]
    assert job_environment("submitit_slurm").get("OMP_NUM_THREADS") == __import__("os").environ.get(
        "OMP_NUM_THREADS"
    )
    argv, launcher = sweep_command(["experiment=smoke"], [], [0, 1, 2], str(tmp_path))
    assert argv[-2:] == ["hydra/launcher=joblib", "hydra.launcher.n_jobs=2"]
    assert job_environment("joblib")["OMP_NUM_THREADS"] == "1"


@pytest.mark.parametrize(
    ("seeds", "message"),
    [
        ("[0,-1]", "experiment.seeds: -1 is negative"),
        ("[2,5,2]", "experiment.seeds: seed 2 given more than once"),
        ("[a]", "experiment.seeds[0]: Value 'a'"),
        ("[1.5]", "experiment.seeds[0]: Value '1.5'"),
        ("[]", "experiment.seeds: empty list"),
    ],
)
def test_bad_seed_list_is_one_line_and_stores_nothing(
    tmp_path: Path, seeds: str, message: str
) -> None:
    root = tmp_path / "store"
    result = CliRunner().invoke(
        app, ["reproduce", "experiment=smoke", f"experiment.seeds={seeds}", f"paths.root={root}"]
    )
    assert result.exit_code == 2, result.stdout + result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and message in lines[0], lines
    assert not root.exists()


# --------------------------------------------------------------------------- tables
def _metrics(
    mean: tuple[float, float, float],
    worst: tuple[float, float, float],
    t_act: float | None,
    fallbacks: int,
) -> dict[str, Any]:
    return {
        "err_mean_mm": dict(zip("xyz", mean, strict=True)),
        "err_max_mm": dict(zip("xyz", worst, strict=True)),
        "T_act": t_act,
        "completed": t_act is not None,
        "fallbacks": fallbacks,
    }


def _trends(*holds: str) -> list[dict[str, str]]:
    claims = ("Circle: A", "Square: B")
    return [
        {"Claim": c, "Paper source": "Table II(a)", "holds": h, "holds_paper": "yes"}
        for c, h in zip(claims, holds, strict=True)
    ]


def _fig4(p: str, tau: str) -> list[dict[str, str]]:
    return [
        {"Control": "MPC 1", "sigma_p_norm_mean_mm": "9.0"},
        {
            "Control": across.SIGMA_RATIO_ROW,
            "sigma_p_norm_mean_mm": p,
            "sigma_tau_norm_mean_Nm": tau,
        },
    ]


def _hand_made() -> list[SeedResult]:
    def seed(
        n: int,
        metrics: dict[str, Any],
        fig4: list[dict[str, str]],
        trends: list[dict[str, str]],
        wall: float,
    ) -> SeedResult:
        return SeedResult(
            n,
            "ok",
            comparison=f"cmp-{n:012d}",
            wall_time_s=wall,
            tables={"fig4_uncertainty": fig4, "trends": trends},
            headers={"trends": ["Claim", "Paper source", "holds", "holds_paper"]},
            runs=[
                StudyRun(f"run-{n}", "circle", "primary", metrics),
                StudyRun(f"run-p{n}", "square", "pinv", _metrics((1, 1, 1), (2, 2, 2), 6.0, 0)),
            ],
        )

    return [
        seed(
            0,
            _metrics((1, 2, 3), (4, 5, 6), 10.0, 0),
            _fig4("2.0", "1.5"),
            _trends("yes", "n/a (real robot)"),
            10.0,
        ),
        seed(
            1,
            _metrics((3, 2, 1), (8, 5, 2), None, 4),
            _fig4("0.5", "3.0"),
            _trends("no (run-1 stopped at the cap)", "yes"),
            20.0,
        ),
        seed(
            2,
            _metrics((2, 6, 2), (6, 1, 4), 12.0, 2),
            _fig4("4.0", ""),
            _trends("yes (run-2 stopped at the cap)", "no"),
            30.0,
        ),
        SeedResult(3, "failed", wall_time_s=5.0, message="collect: boom"),
    ]


def test_runs_across_seeds_exact() -> None:
    md, flat = across.runs_across_seeds(_hand_made())
    rows = {(r[0], r[1]): r for r in flat.rows}
    assert set(rows) == {("Circle", "MPC 1"), ("Square", "Pseudo-inverse")}
    row = dict(zip(flat.header, rows[("Circle", "MPC 1")], strict=True))
    assert row["seeds"] == 3 and row["completed"] == 2  # the failed seed 3 is left out
    expected = {
        "err_mean_x_mm": (2, 3, 2),
        "err_mean_y_mm": (2, 6, 4),
        "err_mean_z_mm": (2, 3, 2),
        "err_max_x_mm": (6, 8, 4),
        "err_max_y_mm": (5, 5, 4),
        "err_max_z_mm": (4, 6, 4),
        "T_act_s": (12.0, "stopped", 2.0),
        "fallbacks": (2, 4, 4),
    }
    for name, (median, worst, spread) in expected.items():
        assert (row[f"{name}_median"], row[f"{name}_worst"], row[f"{name}_spread"]) == (
            median,
            worst,
            spread,
        ), name
    square = dict(zip(flat.header, rows[("Square", "Pseudo-inverse")], strict=True))
    assert square["err_max_x_mm_spread"] == 0 and square["T_act_s_worst"] == 6.0
    cells = dict(zip(md.header, md.rows[0], strict=True))
    assert cells["completed"] == "2 of 3"
    assert cells["mean ∣e∣ y (mm)"] == "2.00 / 6.00 / 4.00"
    assert cells["T_act (s)"] == "12.00 / stopped / 2.00"
    assert "stopped" in flat.to_csv().splitlines()[1]


def test_sigma_and_trends_across_seeds_exact() -> None:
    sigma = across.sigma_across_seeds(_hand_made())
    assert sigma.header == [
        "ratio",
        "seed 0",
        "seed 1",
        "seed 2",
        "median",
        "worst",
        "spread",
        "> 1 at",
    ]
    p, tau = sigma.rows
    assert p[1:] == [2.0, 0.5, 4.0, 2.0, 0.5, 3.5, "2 of 3 seeds"]
    assert tau[1:] == [1.5, 3.0, None, 2.25, 1.5, 1.5, "2 of 2 seeds"]
    trends = across.trends_across_seeds(_hand_made())
    assert [r[2:4] for r in trends.rows] == [
        ["holds at 2 of 3 seeds", "1"],
        ["holds at 1 of 2 seeds", "2"],
    ]
    assert across.verdict("n/a (real robot, Table V)") is None
    assert across.verdict("") is None and across.verdict("No") is False


def test_per_seed_csv_and_jobs_line() -> None:
    results = _hand_made()
    rows = list(csv.reader(io.StringIO(across.per_seed_csv(results, "trends"))))
    assert rows[0] == ["seed", "Claim", "Paper source", "holds", "holds_paper"]
    assert [r[0] for r in rows[1:]] == ["0", "0", "1", "1", "2", "2"]
    assert rows[3] == ["1", "Circle: A", "Table II(a)", "no (run-1 stopped at the cap)", "yes"]
    assert across.table_stems(results) == ["fig4_uncertainty", "trends"]
    table, line = across.jobs_table(results, study_seconds=26.0)
    assert line == (
        "Study wall time 26.0 s; sum of the job wall times 65.0 s; speed-up (sum / study) 2.50×."
    )
    assert table.rows[3] == ["3", "FAILED: collect: boom", "–", 5.0]
    text = across.report_markdown("smoke", results, 26.0, "himpc reproduce x", "joblib", "/s")
    assert "**Failed seeds** (left out of every table below): seed 3: collect: boom" in text
    assert "[seed 2](seed-2/report.md)" in text and "[trends_seeds.csv](trends_seeds.csv)" in text
    assert math.isinf(across.spread_of([1.0, math.inf]).worst)


# --------------------------------------------------------------------------- store, launch
def _fake_study(store: ArtifactStore, n: int) -> str:
    """A comparison artifact with one run (metrics.json) in ``store``; its id."""
    run_id = f"run-{n:012x}"
    store.write_artifact(
        "runs",
        run_id,
        {"metrics.json": json.dumps(_metrics((n, 1.0, 1.0), (2.0, 2.0, 2.0), 5.0, n)).encode()},
        {},
    )
    cmp_id = f"cmp-{n:012x}"
    trends = "Claim,Paper source,holds,holds_paper\nCircle: A,Table II(a),yes,yes\n"
    fig4 = (
        f"Control,sigma_p_norm_mean_mm,sigma_tau_norm_mean_Nm\n"
        f"{across.SIGMA_RATIO_ROW},{n + 1.5},2.0\n"
    )
    content = {"runs": [{"id": run_id, "role": "circle10", "controller_key": "himpc"}]}
    store.write_artifact(
        "comparisons",
        cmp_id,
        {
            "comparison.json": json.dumps(content).encode(),
            "trends.csv": trends.encode(),
            "fig4_uncertainty.csv": fig4.encode(),
            "report.md": b"# x\n",
        },
        {},
    )
    return cmp_id


def test_load_seed_reads_the_comparison_and_its_runs(tmp_path: Path) -> None:
    store = ArtifactStore(tmp_path)
    cmp_id = _fake_study(store, 2)
    result = across.load_seed(store, 7, {"status": "ok", "comparison": cmp_id, "wall_time_s": 3.0})
    assert result.ok and result.seed == 7 and result.wall_time_s == 3.0
    assert sorted(result.tables) == ["fig4_uncertainty", "trends"]
    assert result.runs[0].role == "circle10" and result.runs[0].metrics["fallbacks"] == 2
    assert across.load_seed(store, 1, None).status == "failed"
    failed = across.load_seed(store, 1, {"status": "failed", "message": "m"})
    assert not failed.ok and failed.message == "m"


def test_a_failing_seed_is_reported_and_fails_the_study(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from himpc_cli.hydra_bridge import compose_config, split_hydra
    from himpc_cli.stages import reproduce_seeds

    store = ArtifactStore(tmp_path / "store")
    cmp_id = _fake_study(store, 0)
    results = tmp_path / "store" / "results" / "smoke"
    stale = results / "seed-1" / "study.json"  # an earlier study's record
    stale.parent.mkdir(parents=True)
    stale.write_text(json.dumps({"status": "ok", "comparison": cmp_id}))
    launched: dict[str, Any] = {}

    def fake_launch(argv: list[str], env: dict[str, str], log_path: Path) -> int:
        launched.update(argv=argv, env=env)
        assert not stale.exists()
        (results / "seed-0").mkdir(parents=True, exist_ok=True)
        (results / "seed-0" / "study.json").write_text(
            json.dumps({"status": "ok", "comparison": cmp_id, "wall_time_s": 4.0})
        )
        (results / "seed-1" / "study.json").write_text(
            json.dumps({"status": "failed", "message": "collect: boom", "wall_time_s": 1.0})
        )
        return 2

    monkeypatch.setattr(reproduce_seeds, "_launch", fake_launch)
    checked: list[int | None] = []
    monkeypatch.setattr(
        "himpc_cli.stages.reproduce.check_study", lambda exp, root, seed=None: checked.append(seed)
    )
    monkeypatch.setattr(
        reproduce_seeds,
        "job_overrides",
        lambda: (["experiment=smoke", "experiment.seeds=[0,1]"], ["hydra.mode=RUN"]),
    )
    job, _ = split_hydra(
        compose_config(
            "reproduce", ["experiment=smoke", "experiment.seeds=[0,1]", f"paths.root={store.root}"]
        )
    )
    with pytest.raises(UserError, match=r"seed 1 failed: collect: boom"):
        reproduce_seeds.run_seed_study(job, store)
    assert checked == [0] and "experiment.seeds=[0],[1]" in launched["argv"]
    assert launched["env"]["OMP_NUM_THREADS"] == "1"
    report = (results / "report.md").read_text()
    assert "seed 1: collect: boom" in report
    assert "speed-up (sum / study)" in report
    sigma = list(csv.reader(io.StringIO((results / "sigma_across_seeds.csv").read_text())))
    assert sigma[0][:2] == ["ratio", "seed 0"] and float(sigma[1][1]) == 1.5
    trends = (results / "trends_seeds.csv").read_text().splitlines()
    assert trends == [
        "seed,Claim,Paper source,holds,holds_paper",
        "0,Circle: A,Table II(a),yes,yes",
    ]


# --------------------------------------------------------------------------- end to end
@pytest.mark.slow
def test_two_seed_smoke_study(tmp_path: Path) -> None:
    root = tmp_path / "store"
    result = CliRunner().invoke(
        app, ["reproduce", "experiment=smoke", "experiment.seeds=[0,1]", f"paths.root={root}"]
    )
    assert result.exit_code == 0, result.stdout + result.stderr
    report = Path(result.stdout.strip().splitlines()[-1])
    folder = root / "results" / "smoke"
    assert report == folder / "report.md"
    studies = [json.loads((folder / f"seed-{s}" / "study.json").read_text()) for s in (0, 1)]
    assert [s["status"] for s in studies] == ["ok", "ok"]
    assert studies[0]["dataset"] != studies[1]["dataset"]
    assert studies[0]["model"] != studies[1]["model"]
    assert not set(studies[0]["runs"].values()) & set(studies[1]["runs"].values())
    assert len(list((root / "runs").iterdir())) == 18
    text = report.read_text()
    assert "holds at" in text and "of 2 seeds" in text and "speed-up" in text
    for seed in (0, 1):
        assert (folder / f"seed-{seed}" / "report.md").is_file()
    rows = list(csv.DictReader(io.StringIO((folder / "table_V_seeds.csv").read_text())))
    assert {r["seed"] for r in rows} == {"0", "1"}
    runs = list(csv.DictReader(io.StringIO((folder / "runs_across_seeds.csv").read_text())))
    assert len(runs) == 9 and all(r["seeds"] == "2" for r in runs)
    sigma = list(csv.DictReader(io.StringIO((folder / "sigma_across_seeds.csv").read_text())))
    assert len(sigma) == 2 and all(float(r["median"]) > 0 for r in sigma)


def test_one_seed_study_records_its_outcome(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from himpc_cli.hydra_bridge import compose_config, split_hydra
    from himpc_cli.stages import reproduce

    def failing(
        cfg: Any,
        store: ArtifactStore,
        exp: Any,
        seed: int | None,
        root: list[str],
        results: Path,
        record: dict[str, Any],
    ) -> str:
        record["dataset"] = "ds-000000000003"
        raise UserError("train-bnn: boom")

    monkeypatch.setattr(reproduce, "check_study", lambda exp, root, seed=None: None)
    monkeypatch.setattr(reproduce, "_run_study", failing)
    job, _ = split_hydra(
        compose_config(
            "reproduce", ["experiment=smoke", "experiment.seeds=[3]", f"paths.root={tmp_path}"]
        )
    )
    folder = tmp_path / "results" / "smoke" / "seed-3"
    folder.mkdir(parents=True)
    (folder / "study.json").write_text('{"status": "ok"}')
    with pytest.raises(UserError, match="boom"):
        reproduce.run_reproduce(job, ArtifactStore(tmp_path))
    record = json.loads((folder / "study.json").read_text())
    assert record["status"] == "failed" and record["message"] == "train-bnn: boom"
    assert record["seed"] == 3 and record["dataset"] == "ds-000000000003"
    assert record["wall_time_s"] >= 0
    monkeypatch.setattr(reproduce, "_run_study", lambda *args: "cmp-000000000003")
    assert reproduce.run_reproduce(job, ArtifactStore(tmp_path)) == "cmp-000000000003"
    record = json.loads((folder / "study.json").read_text())
    assert record["status"] == "ok" and record["comparison"] == "cmp-000000000003"
