"""``himpc reproduce experiment=smoke`` end to end (~60 s): every table and figure file
exists and is well formed, the report links them, and a second call reuses everything."""

from __future__ import annotations

import csv
import io
import re
from pathlib import Path

import matplotlib.image as mpimg
import pytest
from typer.testing import CliRunner

from himpc_cli.cli import app

TABLES = (
    "table_I_kinematic",
    "table_I_dynamic",
    "table_II_a",
    "table_II_b",
    "fig4_uncertainty",
    "table_V",
    "trends",
)
FIGURES = (
    "fig3_paths.png",
    "fig4_uncertainty.png",
    "fig7_errors_circle.png",
    "fig7_errors_square.png",
    "fig7_errors_circle10.png",
)


@pytest.mark.slow
def test_smoke_study(tmp_path: Path) -> None:
    root = tmp_path / "store"
    result = CliRunner().invoke(app, ["reproduce", "experiment=smoke", f"paths.root={root}"])
    assert result.exit_code == 0, result.stdout + result.stderr
    report = Path(result.stdout.strip().splitlines()[-1])
    assert report == root / "results" / "smoke" / "report.md" and report.is_file()
    folder = report.parent
    text = report.read_text()
    for stem in TABLES:
        rows = list(csv.reader(io.StringIO((folder / f"{stem}.csv").read_text())))
        assert len(rows) >= 3 and len({len(r) for r in rows}) == 1, stem
        assert any(h.endswith("_paper") for h in rows[0]), stem
        md = (folder / f"{stem}.md").read_text().splitlines()
        table = [line for line in md if line.startswith("|")]
        assert len(table) >= 4 and len({line.count("|") for line in table}) == 1, stem
        tex = (folder / f"{stem}.tex").read_text()
        assert r"\begin{tabular}" in tex and r"\end{table}" in tex, stem
        assert f"]({stem}.csv)" in text
    for name in FIGURES:
        image = mpimg.imread(folder / name)
        assert image.ndim == 3 and image.shape[0] > 200 and image.shape[1] > 200, name
        assert f"]({name})" in text
    for link in re.findall(r"\]\(([^)]+)\)", text):
        assert (folder / link).exists(), link
    assert len(list((root / "runs").iterdir())) == 9
    assert "Study steps" in text and "trends" in text.lower()

    again = CliRunner().invoke(app, ["reproduce", "experiment=smoke", f"paths.root={root}"])
    assert again.exit_code == 0, again.stdout + again.stderr
    assert len(list((root / "runs").iterdir())) == 9
    steps = [
        line
        for line in report.read_text().splitlines()
        if line.startswith(("| collect", "| train-bnn", "| track"))
    ]
    assert len(steps) == 11 and all(line.endswith("| yes |") for line in steps), steps


def test_experiment_group_defaults_and_bad_option() -> None:
    from omegaconf import OmegaConf

    from himpc_cli.config.schema import ExperimentConfig
    from himpc_cli.hydra_bridge import compose_config, split_hydra

    job, _ = split_hydra(compose_config("reproduce", []))
    assert OmegaConf.to_object(job).experiment == ExperimentConfig()
    smoke, _ = split_hydra(compose_config("reproduce", ["experiment=smoke"]))
    assert "collection=smoke" in smoke.experiment.collect
    result = CliRunner().invoke(app, ["reproduce", "experiment=nope"])
    assert result.exit_code == 2 and "experiment: unknown option 'nope'" in result.stderr


def test_track_overrides_per_path_and_controller() -> None:
    from omegaconf import OmegaConf

    from himpc_cli.config.schema import ExperimentConfig
    from himpc_cli.stages.reproduce import compose_stage, track_overrides

    exp = OmegaConf.structured(
        ExperimentConfig(
            track=["run.settle_time=1.0"],
            path_overrides={"square": ["controller.primary.weights.scaling=5.0"]},
            controller_overrides={"square": {"himpc": ["controller.primary.weights.scaling=7.0"]}},
        )
    )
    assert track_overrides(exp, "square", "himpc", "md-1") == [
        "run.settle_time=1.0",
        "controller=himpc",
        "path=square",
        "controller.primary.weights.scaling=5.0",
        "controller.primary.weights.scaling=7.0",
        "model=md-1",
    ]
    assert track_overrides(exp, "square", "primary", "md-1")[3:] == [
        "controller.primary.weights.scaling=5.0",
        "model=md-1",
    ]
    assert track_overrides(exp, "circle", "himpc", "md-1") == [
        "run.settle_time=1.0",
        "controller=himpc",
        "path=circle",
        "model=md-1",
    ]
    # the later override wins in the composed config
    cfg = compose_stage("track", track_overrides(exp, "square", "himpc", "latest"))
    assert cfg.controller.primary.weights.scaling == 7.0 and cfg.path.shape == "square"
