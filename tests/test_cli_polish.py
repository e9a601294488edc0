"""CLI polish: every stage's ``--help`` lists its config keys with units and examples
that really compose; ``--cfg job`` without the mandatory keys; ``himpc show`` for every
artifact kind; listings complete when piped and as ``--json``."""

from __future__ import annotations

import json
import shlex
from pathlib import Path

import pytest
from cli_helpers import assert_user_error, himpc

from himpc_cli.cli_help import EXAMPLES
from himpc_cli.config.docs import config_keys, field_docs, first_sentence, unit_of
from himpc_cli.control.config import PathConfig
from himpc_cli.hydra_bridge import StageSpec, compose_config, validate_stage
from himpc_cli.store import ArtifactStore

STAGES = {
    "collect": "collect",
    "import-data": "import_data",
    "train-bnn": "train_bnn",
    "evaluate-model": "evaluate_model",
    "track": "track",
    "compare": "compare",
    "reproduce": "reproduce",
}


# ----------------------------------------------------------------------- docs
def test_field_docs_and_units() -> None:
    docs = field_docs(PathConfig)
    assert docs["duration"] == "Desired execution time T [s]."
    assert unit_of(docs["duration"]) == "s" and unit_of(docs["length_to_m"]) == "m/unit"
    assert unit_of("Share of samples in [0, 1].") == ""  # an interval is no unit
    assert unit_of("A file. Its column t [s].") == ""  # only the first sentence counts
    assert (
        first_sentence("... or after 5 s [s], whichever first. More.")
        == "... or after 5 s [s], whichever first."
    )
    keys = {k.key: k for k in config_keys(compose_config("track", [], with_hydra=False))}
    assert keys["path.duration"].unit == "s" and keys["path.duration"].default == "60.0"
    assert keys["run.settle_tolerance"].unit == "m"
    assert keys["controller.primary.dt"].unit == "s"
    assert keys["model"].default == "latest" and keys["posterior"].default == "laplace"
    undocumented = [k.key for k in keys.values() if not k.doc]
    assert not undocumented, undocumented


FAST_STAGES = ("track", "import-data")
"""The stages checked in the default suite (each help composes a config: ~1-2 s here)."""


def _slow_rest(names: list[str]) -> list:
    return [pytest.param(n, marks=pytest.mark.slow) if n not in FAST_STAGES else n for n in names]


@pytest.mark.parametrize("name", _slow_rest(list(STAGES)))
def test_stage_help_lists_keys_and_examples(runner, name: str) -> None:
    from himpc_cli.cli import app

    result = runner.invoke(app, [name, "--help"])
    assert result.exit_code == 0, result.output
    out = result.stdout
    assert "Examples" in out and f"Config keys of `himpc {name}`" in out, name
    for line, _ in EXAMPLES[name]:
        assert line in out, (name, line)
    assert "collection.n_samples=2000" not in out and "keys unavailable" not in out
    keys = config_keys(compose_config(STAGES[name], [], with_hydra=False))
    listed = {row.split("│")[1].strip() for row in out.splitlines() if row.startswith("│")}
    missing = [k.key for k in keys if k.key not in listed]
    assert not missing, missing


def test_help_key_table_units(runner) -> None:
    from himpc_cli.cli import app

    track = runner.invoke(app, ["track", "--help"]).stdout
    rows = {
        line.split("│")[1].strip(): line
        for line in track.splitlines()
        if line.startswith("│") and line.split("│")[1].strip()
    }
    assert "path.vertices" in rows and "path.interpolation" in rows
    assert rows["path.duration"].split("│")[3].strip() == "s"
    assert rows["run.workspace_check_step"].split("│")[3].strip() == "s"
    imp = runner.invoke(app, ["import-data", "--help"]).stdout
    assert "│ file " in imp and "???" in imp and "columns.motors" in imp


@pytest.mark.parametrize("name", _slow_rest(list(EXAMPLES)))
def test_help_examples_are_real(name: str) -> None:
    """Every example composes and passes the checks a run does before anything runs."""
    spec = StageSpec(name, STAGES[name], "unused:run")
    for line, _ in EXAMPLES[name]:
        words = shlex.split(line)
        assert words[:2] == ["himpc", name], line
        args = words[2:]
        multirun = "-m" in args
        validate_stage(spec, [a for a in args if a != "-m"], multirun)


# ----------------------------------------------------------------------- --cfg job
def test_cfg_job_without_mandatory_keys() -> None:
    shown = himpc("import-data", "--cfg", "job")
    assert shown.exit_code == 0, shown.output
    assert "file: ???" in shown.stdout and "robot_name: user_robot" in shown.stdout
    assert "required before running: file" in shown.stderr
    assert himpc("import-data", "--cfg", "job", "--resolve").exit_code == 0
    # still checked: unknown keys and types
    assert_user_error(himpc("import-data", "--cfg", "job", "nope=1"), "nope")
    assert_user_error(himpc("import-data", "--cfg", "job", "test_fraction=abc"), "test_fraction")
    # and a real run still needs the key
    assert_user_error(himpc("import-data"), "file")


# ----------------------------------------------------------------------- show / listings
LONG_ROBOT = "a_robot_name_that_is_much_longer_than_eighty_columns_allow_" + "x" * 40


def _manifest_store(root: Path) -> dict[str, str]:
    """One artifact of each kind, hand-made (manifests and the small files views read)."""
    store = ArtifactStore(root)
    robot = {"name": LONG_ROBOT, "n_motors": 2, "motor_names": ["m0", "m1"]}
    ids = {
        "dataset": "ds-aaaaaaaaaaaa",
        "model": "md-bbbbbbbbbbbb",
        "evaluation": "ev-cccccccccccc",
        "run": "run-dddddddddddd",
        "comparison": "cmp-eeeeeeeeeeee",
    }
    store.write_artifact(
        "datasets",
        ids["dataset"],
        {"samples.npz": b"x"},
        {
            "robot": robot,
            "source": "simulation",
            "n_samples": 3,
            "split": {"train": 2},
            "columns": ["t", "theta_0", "theta_1", "p_x", "p_y", "p_z"],
            "config": {"seed": 1},
            "lineage": {"source": "simulation"},
        },
    )
    store.write_artifact(
        "models",
        ids["model"],
        {"kinematic.npz": b"w"},
        {
            "robot": robot,
            "lineage": {"dataset": ids["dataset"]},
            "seed": 0,
            "training_seconds": {"kinematic": 1.5},
            "groups": {
                "kinematic": {"bnn": {"spec": {"n_networks": 3, "n_inputs": 2, "hidden": [20]}}}
            },
        },
    )
    metrics = {
        "kinematic": {
            "labels": ["x", "y", "z"],
            "unit": "mm",
            "rmse_train": [0.1, 0.2, 0.3],
            "rmse_test": [0.4, 0.5, 0.6],
        }
    }
    store.write_artifact(
        "evaluations",
        ids["evaluation"],
        {"metrics.json": json.dumps(metrics).encode(), "table_I_kinematic.md": b"|"},
        {"robot": robot, "lineage": {"model": ids["model"], "dataset": ids["dataset"]}},
    )
    run_metrics = {
        "err_mean_mm": {"x": 1.25, "y": 2.5, "z": 0.5},
        "n_steps": 30,
        "err_max_mm": {"x": 3.0, "y": 4.0, "z": 1.0},
    }
    store.write_artifact(
        "runs",
        ids["run"],
        {"metrics.json": json.dumps(run_metrics).encode()},
        {
            "robot": robot,
            "controller": "himpc",
            "feedback": "none",
            "posterior": "meanfield",
            "path": {
                "shape": "polygon",
                "vertices": [[0, 0], [1, 0], [0, 1]],
                "duration": 60.0,
                "start": "on_path",
            },
            "completed": True,
            "stop_reason": "path time reached T",
            "primary_metric": {"err_norm_mean_mm": 2.8125},
            "lineage": {"model": ids["model"], "dataset": ids["dataset"]},
        },
    )
    store.write_artifact(
        "comparisons",
        ids["comparison"],
        {
            "comparison.json": json.dumps({"tables": ["other_paths"], "figures": []}).encode(),
            "report.md": b"#",
        },
        {"robot": robot, "lineage": {"runs": [ids["run"]]}},
    )
    return ids


def test_show_every_kind(tmp_path: Path) -> None:
    ids = _manifest_store(tmp_path)
    expect = {
        "dataset": "theta_{0..1}",
        "model": "kinematic 3x2→20→1",
        "evaluation": "kinematic test  RMSE x 0.4, y 0.5, z 0.6 mm",
        "run": "polygon 3 vertices, T = 60 s, from on_path",
        "comparison": "other_paths",
    }
    for kind, artifact in ids.items():
        for ref in (artifact, artifact[: len(artifact) - 8]):
            result = himpc("show", ref, "--root", tmp_path)
            assert result.exit_code == 0, result.output
            assert f"kind  {kind}" in result.stdout and expect[kind] in result.stdout, (
                kind,
                result.stdout,
            )
            assert LONG_ROBOT in result.stdout  # not cut when piped
        by_kind = himpc("show", "latest", "--kind", kind, "--root", tmp_path)
        assert f"id  {artifact}" in by_kind.stdout
        as_json = himpc("show", artifact, "--json", "--root", tmp_path)
        assert json.loads(as_json.stdout)["id"] == artifact
    newest = himpc("show", "latest", "--root", tmp_path)
    assert "kind  comparison" in newest.stdout
    assert_user_error(himpc("show", "zzzz", "--root", tmp_path), "no artifact 'zzzz'")
    assert_user_error(
        himpc("show", "latest", "--kind", "robot", "--root", tmp_path),
        "--kind: unknown artifact kind 'robot'",
    )
    assert_user_error(himpc("show", "run-0000", "--root", tmp_path), "no run 'run-0000'")


@pytest.mark.parametrize("command", ["datasets", "models", "evaluations", "runs", "comparisons"])
def test_listings_complete_when_piped_and_as_json(tmp_path: Path, command: str) -> None:
    ids = _manifest_store(tmp_path)
    artifact = ids[command.removesuffix("s")]
    piped = himpc(command, "--root", tmp_path)
    assert piped.exit_code == 0, piped.output
    line = next(x for x in piped.stdout.splitlines() if artifact in x)
    assert LONG_ROBOT in line or command == "runs", line  # one row, nothing cut
    assert "…" not in piped.stdout
    rows = json.loads(himpc(command, "--json", "--root", tmp_path).stdout)
    assert [r["id"] for r in rows] == [artifact]
    if command == "runs":
        assert rows[0]["path"] == "polygon 3 vertices, T 60 s, on_path"
        assert rows[0]["mean ‖e‖ mm"] == "2.81"
    else:
        assert rows[0]["robot"] == LONG_ROBOT
    empty = himpc(command, "--json", "--root", tmp_path / "empty")
    assert json.loads(empty.stdout) == []
