"""The ablation study (``himpc reproduce experiment=ablation``): each variant's composed
track config differs from the baseline's in exactly its intended keys; the tables across
the variants (``comparison/ablation.py``) on hand-made metrics; a bad variant name or
override is one line, exit 2, nothing stored; a smoke-size ablation end to end (slow) and
the docs page generated from it."""

from __future__ import annotations

import csv
import io
import json
from pathlib import Path
from typing import Any

import pytest
import yaml
from omegaconf import OmegaConf
from script_module import load_script
from typer.testing import CliRunner

from himpc_cli.cli import app
from himpc_cli.comparison import ablation
from himpc_cli.comparison.ablation import StudyRun, VariantResult
from himpc_cli.hydra_bridge import compose_config
from himpc_cli.stages.reproduce import track_overrides
from himpc_cli.stages.reproduce_ablation import (
    variant_experiment,
    variant_names,
    variant_overrides,
)

BOTH = ("controller.primary", "controller.secondary")
INTENDED: dict[str, dict[str, Any]] = {
    "baseline": {},
    "meanfield": {"posterior": "meanfield"},
    "meanfield_torque": {"dynamic_posterior": "meanfield"},
    "no_tightening_cap": {f"{c}.tightening_cap": None for c in BOTH},
    "no_torque_margin": {f"{c}.torque_model_margin": 0.0 for c in BOTH},
    "no_acceleration_bound": {f"{c}.max_acceleration": 0.0 for c in BOTH},
    "no_velocity_envelope": {f"{c}.velocity_envelope": 0.0 for c in BOTH},
    "no_slack_linear": {f"{c}.weights.slack_linear": [0.0] for c in BOTH},
    "no_command_margin": {"controller.command_margin": 0.0},
    "home_roll_zero": {"run.home_roll": "zero"},
    "no_home_positioning": {"run.home_branch": "none"},
    "no_step_extrapolation": {"controller.secondary.solver.trust_extrapolation": 0},
}
"""Each variant of conf/experiment/ablation.yaml: the keys it changes and their values
(the paper's choice); ``paper`` changes all of them at once."""
INTENDED["paper"] = {
    key: value
    for name, keys in INTENDED.items()
    if name != "meanfield_torque"  # posterior=meanfield already sets both groups
    for key, value in keys.items()
}


def _flat(data: Any, prefix: str = "") -> dict[str, Any]:
    if isinstance(data, dict):
        out: dict[str, Any] = {}
        for key, value in data.items():
            out.update(_flat(value, f"{prefix}{key}."))
        return out
    return {prefix[:-1]: data}


def _track(exp: Any, name: str, controller: str, path: str) -> dict[str, Any]:
    overrides = track_overrides(
        variant_experiment(exp, name), path, controller, "md-0", None, variant_overrides(exp, name)
    )
    cfg = compose_config("track", overrides, with_hydra=False)
    return _flat(OmegaConf.to_container(cfg, resolve=True))


def _changed(base: dict[str, Any], config: dict[str, Any]) -> dict[str, Any]:
    return {k: config.get(k) for k in set(base) | set(config) if base.get(k) != config.get(k)}


def _assignment(override: str) -> tuple[str, Any]:
    key, value = override.split("=", 1)
    return key, yaml.safe_load(value)


def test_variants_name_exactly_their_keys() -> None:
    """Each variant's overrides set exactly its intended keys (the baseline and the
    paper-faithful variant composed; every variant: ``..._compose_to_exactly...``)."""
    exp = compose_config("reproduce", ["experiment=ablation"], with_hydra=False).experiment
    assert variant_names(exp) == list(INTENDED)
    assert list(variant_experiment(exp, "baseline").controllers) == ["primary", "himpc", "pinv"]
    assert list(variant_experiment(exp, "paper").controllers) == ["primary", "himpc"]
    for name, intended in INTENDED.items():
        assigned = dict(_assignment(o) for o in variant_overrides(exp, name))
        if name == "paper":
            assigned.pop("dynamic_posterior", None)
        assert assigned == intended, name
    base = _track(exp, "baseline", "himpc", "square")
    assert _changed(base, _track(exp, "paper", "himpc", "square")) == INTENDED["paper"]


@pytest.mark.slow
def test_every_variant_composes_to_exactly_its_keys() -> None:
    exp = compose_config("reproduce", ["experiment=ablation"], with_hydra=False).experiment
    base = _track(exp, "baseline", "himpc", "square")
    for name, intended in INTENDED.items():
        assert _changed(base, _track(exp, name, "himpc", "square")) == intended, name
    primary = _track(exp, "baseline", "primary", "circle10")
    assert _changed(primary, _track(exp, "paper", "primary", "circle10")) == INTENDED["paper"]


def test_variant_overrides_come_after_the_paths() -> None:
    exp = OmegaConf.create(
        {
            "track": ["run.settle_time=1.0"],
            "path_overrides": {"square": ["controller.command_margin=0.01"]},
            "controller_overrides": {},
        }
    )
    overrides = track_overrides(exp, "square", "himpc", "md-1", 3, ["controller.command_margin=0"])
    assert overrides == [
        "run.settle_time=1.0",
        "controller=himpc",
        "path=square",
        "controller.command_margin=0.01",
        "controller.command_margin=0",
        "model=md-1",
        "seed=3",
    ]
    assert track_overrides(exp, "circle", "pinv", "md-1") == [
        "run.settle_time=1.0",
        "controller=pinv",
        "path=circle",
        "model=md-1",
    ]


# --------------------------------------------------------------------------- tables
def _metrics(
    mean: tuple[float, float, float],
    worst: tuple[float, float, float],
    tau_max: list[float],
    fallbacks: int,
    sigma_p: float,
) -> dict[str, Any]:
    return {
        "err_mean_mm": dict(zip("xyz", mean, strict=True)),
        "err_max_mm": dict(zip("xyz", worst, strict=True)),
        "vel_max": [1.0, 2.0],
        "velocity_bound": [10.0, 10.0],
        "tau_max": tau_max,
        "torque_bound": [0.5, 0.5],
        "theta_max": [0.1, 0.1],
        "position_bound": [1.0, 1.0],
        "any_violation": any(t > 0.5 for t in tau_max),
        "fallbacks": fallbacks,
        "sigma_p_norm_mean_mm": sigma_p,
        "completed": True,
    }


def _trend(claim: str, holds: str, paper: str) -> dict[str, str]:
    return {"Claim": claim, "Paper source": "Table II(b)", "holds": holds, "holds_paper": paper}


def _results() -> list[VariantResult]:
    base = VariantResult(
        "baseline",
        [],
        "ok",
        comparison="cmp-1",
        wall_time_s=10.0,
        trends=[
            _trend("Circle: MPC 1 violates a bound", "no", "yes"),
            _trend("Circle: Hi-MPC keeps every bound", "yes", "yes"),
            {
                "Claim": "Circle: Hi-MPC mean ‖e‖ < pseudo-inverse",
                "Paper source": "Table V",
                "holds": "yes",
                "holds_paper": "n/a (real robot)",
            },
        ],
        runs=[
            StudyRun(
                "run-a", "circle", "primary", _metrics((1, 2, 3), (4, 5, 6), [0.4, 0.3], 0, 2.0)
            ),
            StudyRun(
                "run-b", "circle", "himpc", _metrics((0.5, 1, 1.5), (2, 3, 1), [0.2, 0.45], 3, 0.5)
            ),
        ],
    )
    paper = VariantResult(
        "paper",
        ["posterior=meanfield"],
        "ok",
        comparison="cmp-2",
        wall_time_s=12.0,
        trends=[
            _trend("Circle: MPC 1 violates a bound", "yes (run-c stopped at the cap)", "yes"),
            _trend("Circle: Hi-MPC keeps every bound", "unknown (no any_violation)", "yes"),
        ],
        runs=[
            StudyRun(
                "run-c", "circle", "primary", _metrics((1, 1, 1), (7, 2, 2), [0.6, 0.8], 0, 1.0)
            ),
            StudyRun(
                "run-d", "circle", "himpc", _metrics((1, 1, 1), (1, 1, 1), [0.1, 0.1], 1, 1.0)
            ),
        ],
    )
    failed = VariantResult("no_cap", ["x=1"], "failed", message="track: boom")
    skipped = VariantResult("no_margin", ["y=0"], ablation.NOT_RUN)
    return [base, paper, failed, skipped]


def test_runs_table_exact() -> None:
    md, flat = ablation.runs_table(_results())
    assert [row[:3] for row in md.text_rows()] == [
        ["baseline", "Circle", "MPC 1"],
        ["baseline", "Circle", "Hi-MPC"],
        ["paper", "Circle", "MPC 1"],
        ["paper", "Circle", "Hi-MPC"],
    ]
    assert md.text_rows()[0][3:] == ["1.00 / 2.00 / 3.00", "6.00", "no", "0", "2.00", "4.00", "yes"]
    assert md.text_rows()[1][3:] == ["0.50 / 1.00 / 1.50", "3.00", "no", "3", "0.50", "4.00", "yes"]
    # motor 2: 0.8 − 0.5 = 0.3 N·m, 60 % of its bound
    assert md.text_rows()[2][5] == "yes: τ +0.3 N·m (+60 %, motor 2)"
    assert md.text_rows()[2][8] == "1.00"
    rows = list(csv.DictReader(io.StringIO(flat.to_csv())))
    assert rows[2]["run"] == "run-c" and float(rows[2]["torque_excess"]) == pytest.approx(0.3)
    assert float(rows[2]["torque_excess_share"]) == pytest.approx(0.6)
    assert float(rows[2]["velocity_excess"]) == 0.0 and rows[2]["any_violation"] == "True"
    assert float(rows[0]["sigma_p_ratio_primary_himpc"]) == 4.0
    assert float(rows[1]["err_max_mm"]) == 3.0


def test_claims_and_summary_exact() -> None:
    md, flat = ablation.claims_table(_results())
    assert md.header == ["Claim", "Paper source", "published", "baseline", "paper"]
    assert md.text_rows() == [
        ["Circle: MPC 1 violates a bound", "Table II(b)", "yes", "no", "yes"],
        ["Circle: Hi-MPC keeps every bound", "Table II(b)", "yes", "yes", "–"],
        ["Circle: Hi-MPC mean ‖e‖ < pseudo-inverse", "Table V", "n/a (real robot)", "yes", "–"],
        ["paper's claims that hold", "", "", "1 of 2", "1 of 1"],
    ]
    assert flat.rows == md.rows
    summary = ablation.summary_table(_results())
    assert summary.text_rows() == [
        ["baseline", "1 of 2", "none", "none", "3", "3.00 / 6.00"],
        ["paper", "1 of 1", "Circle", "none", "1", "1.00 / 7.00"],
    ]


def test_report_files_name_the_failed_variant() -> None:
    files = ablation.report_files("ablation", _results(), 30.0, "himpc reproduce", "/store")
    assert set(files) == {
        "report.md",
        "ablation.md",
        "ablation.json",
        "ablation_claims.csv",
        "ablation_claims_table.md",
        "ablation_runs.csv",
        "ablation_runs_table.md",
    }
    report = files["report.md"].decode()
    assert "**Failed variants**" in report and "no_cap: track: boom" in report
    assert "[paper](paper/report.md)" in report
    data = json.loads(files["ablation.json"])
    assert [v["status"] for v in data["variants"]] == ["ok", "ok", "failed", "not run"]
    assert "**Not run** (experiment.only_variants): no_margin." in report
    assert "(no_margin/report.md)" not in report
    assert data["runs"]["rows"][0][0] == "baseline"


def test_docs_page_from_the_report(tmp_path: Path) -> None:
    gen = load_script("gen_docs")
    folder = tmp_path / "ablation"
    folder.mkdir()
    files = ablation.report_files("ablation", _results(), 30.0, "himpc reproduce x", "/store")
    (folder / "ablation.json").write_bytes(files["ablation.json"])
    page = gen.ablation_markdown(folder)
    for anchor in ("{#baseline}", "{#paper}", "{#no_cap}", "{#claims}", "{#tool-geometry}"):
        assert anchor in page
    assert (
        "| Circle | MPC 1 | 1.00 / 1.00 / 1.00 | 7.00 | yes: τ +0.3 N·m (+60 %, motor 2) |" in page
    )
    assert "**Failed**: track: boom" in page
    assert "### no_margin {#no_margin}" in page and "Not run in this study" in page
    docs = tmp_path / "docs"
    docs.mkdir()
    assert gen.main(["--docs", str(docs), "--ablation", str(folder)]) == 0
    assert (docs / "ablation.md").read_text(encoding="utf-8") == page
    assert gen.main(["--docs", str(docs), "--ablation", str(tmp_path)]) == 2
    (folder / "ablation.json").write_text("{}", encoding="utf-8")
    assert gen.main(["--docs", str(docs), "--ablation", str(folder)]) == 2


# --------------------------------------------------------------------------- CLI errors
@pytest.mark.parametrize(
    ("overrides", "message"),
    [
        (["experiment.only_variants=[baseline,nope]"], "experiment.only_variants: 'nope'"),
        (
            ["+experiment.variant_controllers.nope=[pinv]"],
            "experiment.variant_controllers: 'nope'",
        ),
        (
            ["experiment.variants.paper=[controller.primary.tightening_cap=7]"],
            "tightening_cap",
        ),
        (["experiment.seeds=[0,1]"], "experiment.seeds: an ablation"),
    ],
)
def test_bad_variant_is_one_line_and_stores_nothing(
    tmp_path: Path, overrides: list[str], message: str
) -> None:
    root = tmp_path / "store"
    result = CliRunner().invoke(
        app, ["reproduce", "experiment=ablation_smoke", *overrides, f"paths.root={root}"]
    )
    assert result.exit_code == 2, result.stdout + result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and message in lines[0], lines
    assert "Traceback" not in result.stdout + result.stderr
    assert not root.exists()


# --------------------------------------------------------------------------- end to end
@pytest.mark.slow
@pytest.mark.timeout(1800)
def test_smoke_ablation_end_to_end(tmp_path: Path) -> None:
    root = tmp_path / "store"
    result = CliRunner().invoke(
        app, ["reproduce", "experiment=ablation_smoke", f"paths.root={root}"]
    )
    assert result.exit_code == 0, result.stdout + result.stderr
    folder = root / "results" / "ablation_smoke"
    assert Path(result.stdout.strip().splitlines()[-1]) == folder / "report.md"
    assert "Ablation: the paper's claims per variant" in result.stdout
    studies = {
        n: json.loads((folder / n / "study.json").read_text()) for n in ("baseline", "paper")
    }
    assert [s["status"] for s in studies.values()] == ["ok", "ok"]
    assert studies["baseline"]["model"] == studies["paper"]["model"]
    assert len(studies["baseline"]["runs"]) == 9 and len(studies["paper"]["runs"]) == 6
    assert not set(studies["baseline"]["runs"].values()) & set(studies["paper"]["runs"].values())
    config = OmegaConf.load(
        root / "runs" / studies["paper"]["runs"]["himpc square"] / "config.yaml"
    )
    assert config.posterior == "meanfield" and config.run.home_roll == "zero"
    assert config.controller.primary.tightening_cap is None
    rows = list(csv.DictReader(io.StringIO((folder / "ablation_runs.csv").read_text())))
    assert len(rows) == 15 and {r["variant"] for r in rows} == {"baseline", "paper"}
    claims = list(csv.DictReader(io.StringIO((folder / "ablation_claims.csv").read_text())))
    assert any(r["Claim"] == "Circle: MPC 1 violates a bound" for r in claims)
    page = load_script("gen_docs").ablation_markdown(folder)
    assert "### paper {#paper}" in page and "### baseline {#baseline}" in page
