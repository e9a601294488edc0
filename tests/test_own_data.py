"""Own data first-class (issue 11): import splits, the file's column names, named unit
factors, per-axis noise, evaluation on another file with the GP baseline, bad input."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

from himpc_cli.bnn import BNNSpec, TrainConfig, train_bnn_group
from himpc_cli.cli import app
from himpc_cli.evaluation.spread import seed_spread
from himpc_cli.store import ArtifactStore

runner = CliRunner()
DATA = Path(__file__).parent / "data"
TRAIN_CSV = DATA / "continuum_train.csv"  # scripts/make_continuum_data.py --rows-per-pattern 150
VAL_CSV = DATA / "continuum_validation.csv"
MAP = [
    "robot_name=sim_continuum",
    "columns.motors=[servo_1_mm,servo_2_mm,servo_3_mm]",
    "columns.tip=[tip_x_mm,tip_y_mm,tip_z_mm]",
    "columns.time=time_s",
    "columns.pattern=pattern",
    "units.motor=length",
    "units.length_to_m=0.001",
    "noise.tip_position_std_xyz=[3.5e-3,5.2e-3,3.5e-4]",
]
FAST = [
    "bnn=smoke",
    "bnn.train.max_epochs=30",
    "bnn.train.lr_decay_epochs=30",
    "own_data.mode=off",  # the paper's settings: these tests are about other options
]
NO_OOD = ["heldout.trajectory=null", "selfmotion.enabled=false", "gp.max_train_rows=150"]


def invoke(*args: str) -> tuple[int, str]:
    result = runner.invoke(app, list(args))
    return result.exit_code, result.output


def last_id(output: str) -> str:
    return output.strip().splitlines()[-1]


def imported(root: Path, file: Path, *extra: str) -> str:
    code, out = invoke("import-data", f"file={file}", f"paths.root={root}", *MAP, *extra)
    assert code == 0, out
    return last_id(out)


def stored(root: Path) -> list[str]:
    return (
        [
            p.name
            for kind in ("datasets", "models", "evaluations")
            for p in (root / kind).glob("*-*")
        ]
        if root.exists()
        else []
    )


@pytest.mark.slow
def test_train_on_one_file_evaluate_on_another(tmp_path: Path) -> None:
    train_id = imported(tmp_path, TRAIN_CSV, "split=none")
    val_id = imported(tmp_path, VAL_CSV, "split=none")
    manifest = json.loads((tmp_path / "datasets" / train_id / "manifest.json").read_text())
    assert "split" not in manifest["columns"] and manifest["split_mode"] == "none"
    assert manifest["noise"]["tip_position_std"] == [3.5e-3, 5.2e-3, 3.5e-4]
    assert manifest["column_aliases"]["servo_2_mm"] == "theta_1"
    assert manifest["trajectories"] == {"0": "sweep", "1": "circle", "2": "radial"}
    frame, _ = ArtifactStore(tmp_path).load_dataset(train_id)
    np.testing.assert_allclose(frame["servo_1_mm"], frame["theta_0"])
    np.testing.assert_allclose(frame["tip_z_mm"], pd.read_csv(TRAIN_CSV)["tip_z_mm"] * 1e-3)
    # the file's own names in the input regex (quoted, as the shell needs)
    code, out = invoke(
        "train-bnn",
        f"paths.root={tmp_path}",
        f"dataset={train_id}",
        *FAST,
        "bnn.kinematic.inputs=['servo_.*']",
    )
    assert code == 0, out
    assert "stopped at the 30-epoch cap" in out  # too short on purpose: the warning
    model = json.loads((tmp_path / "models" / last_id(out) / "manifest.json").read_text())
    kin = model["groups"]["kinematic"]
    assert kin["columns"]["inputs"] == ["servo_1_mm", "servo_2_mm", "servo_3_mm"]
    noise = np.sqrt(kin["bnn"]["spec"]["noise_var"])  # per axis from the dataset, in m
    np.testing.assert_allclose(noise, [3.5e-3, 5.2e-3, 3.5e-4])
    assert model["warnings"] and model["epochs_run"]["kinematic"] == 30
    code, out = invoke(
        "evaluate-model", f"paths.root={tmp_path}", f"dataset={val_id}", *NO_OOD, "gp.enabled=true"
    )
    assert code == 0, out
    folder = tmp_path / "evaluations" / last_id(out)
    table = pd.read_csv(folder / "table_I_kinematic.csv")
    assert table.iloc[:, 0].tolist() == ["Evaluation set", "Evaluation set: ARD GP baseline"]
    assert "(paper)" not in out and "injected noise" not in out
    metrics = json.loads((folder / "metrics.json").read_text())["kinematic"]
    assert metrics["evaluated_rows"] == "Evaluation set"
    # imported data: the GP on every training row (450, sparse with 150 inducing rows)
    assert len(metrics["gp"]["rmse"]) == 3 and metrics["gp"]["n_train"] == 450
    # the rose pattern's tip spans ±55 mm: both models must be far better than that
    assert max(metrics["rmse_evaluation"]) < 15.0 and max(metrics["gp"]["rmse"]) < 15.0
    # on the model's own dataset without a split: every row, labelled so
    code, out = invoke("evaluate-model", f"paths.root={tmp_path}", *NO_OOD, "gp.enabled=false")
    assert code == 0, out
    table = pd.read_csv(tmp_path / "evaluations" / last_id(out) / "table_I_kinematic.csv")
    assert table.iloc[:, 0].tolist() == ["All data"]


@pytest.mark.parametrize(
    "extra, test_patterns",
    [
        (["split=by_trajectory", "test_patterns=[radial]"], {"radial"}),
        (["split=by_trajectory", "test_fraction=0.3", "seed=4"], None),
    ],
)
def test_split_by_trajectory(
    tmp_path: Path, extra: list[str], test_patterns: set[str] | None
) -> None:
    frame, _ = ArtifactStore(tmp_path).load_dataset(imported(tmp_path, TRAIN_CSV, *extra))
    test = set(frame.loc[frame["split"] == "test", "pattern"])
    train = set(frame.loc[frame["split"] == "train", "pattern"])
    assert not test & train and test and train  # whole patterns on one side
    if test_patterns is not None:
        assert test == test_patterns


def test_split_by_column_and_random(tmp_path: Path) -> None:
    table = pd.read_csv(TRAIN_CSV)
    table["role"] = np.where(np.arange(len(table)) % 4 == 0, "Test", "train")
    path = tmp_path / "with_role.csv"
    table.to_csv(path, index=False)
    frame, _ = ArtifactStore(tmp_path).load_dataset(
        imported(tmp_path, path, "split=by_column", "columns.split=role")
    )
    assert (frame["split"] == np.where(table["role"] == "Test", "test", "train")).all()
    frame, _ = ArtifactStore(tmp_path).load_dataset(
        imported(tmp_path, TRAIN_CSV, "split=random", "test_fraction=0.2")
    )
    assert (frame["split"] == "test").sum() == 90


def test_unmatched_regex_lists_the_columns(tmp_path: Path) -> None:
    imported(tmp_path, TRAIN_CSV, "split=none")
    code, out = invoke(
        "train-bnn", f"paths.root={tmp_path}", *FAST, "bnn.kinematic.inputs=['motor_.*']"
    )
    assert code == 2 and "bnn.kinematic.inputs: no column of the dataset matches" in out
    assert "servo_1_mm" in out and "theta_0" in out


def test_leakage_is_refused(tmp_path: Path) -> None:
    imported(tmp_path, TRAIN_CSV, "split=none")
    before = stored(tmp_path)
    code, out = invoke(
        "train-bnn", f"paths.root={tmp_path}", *FAST, "bnn.kinematic.inputs=['servo_.*','tip_x_mm']"
    )
    assert code == 2, out
    assert "'tip_x_mm' (= 'p_x') also used as target (leakage)" in out
    assert stored(tmp_path) == before


def _with_duplicate_header(tmp_path: Path) -> Path:
    lines = TRAIN_CSV.read_text().splitlines()
    lines[0] = lines[0].replace("tip_z_mm", "tip_y_mm")
    path = tmp_path / "dup.csv"
    path.write_text("\n".join(lines) + "\n")
    return path


def _tiny(tmp_path: Path) -> Path:
    path = tmp_path / "tiny.csv"
    pd.read_csv(TRAIN_CSV).iloc[:3].to_csv(path, index=False)
    return path


BAD = [
    (["units.length_to_m=0"], "units.length_to_m: a unit factor must be a finite number > 0"),
    (["units.angle_to_rad=-1"], "units.angle_to_rad: a unit factor must be"),
    (["units.torque_to_nm=0"], "units.torque_to_nm: a unit factor must be"),
    (["units.motor=degree"], "units.motor: 'degree' is not one of angle, length"),
    (
        ["columns.tip=[tip_x_mm,servo_1_mm,tip_z_mm]"],
        "columns.motors and columns.tip: column 'servo_1_mm' is mapped twice",
    ),
    (
        ["columns.motors=[servo_1_mm,servo_1_mm,servo_3_mm]"],
        "columns.motors: column 'servo_1_mm' is mapped twice",
    ),
    (
        ["split=by_trajectory", "test_patterns=[sweep,circle,radial]"],
        "gives 450 test and 0 train rows; a split needs ≥ 1 test and ≥ 2 train rows",
    ),
    (
        ["split=by_trajectory", "test_patterns=[rose]"],
        "test_patterns: no pattern(s) rose in column 'pattern'",
    ),
    (["split=random", "test_fraction=1.0"], "test_fraction: must be in (0, 1)"),
    (["split=by_column"], "split=by_column: name the column holding train/test"),
    (["noise.tip_position_std_xyz=[1e-3,2e-3]"], "noise.tip_position_std_xyz: needs 3"),
    (["noise.tip_position_std=0"], "noise.tip_position_std: must be > 0"),
]


@pytest.mark.parametrize("extra, message", BAD)
def test_bad_import_config(tmp_path: Path, extra: list[str], message: str) -> None:
    code, out = invoke("import-data", f"file={TRAIN_CSV}", f"paths.root={tmp_path}", *MAP, *extra)
    assert code == 2, out
    assert message in out and "Traceback" not in out
    assert len(out.strip().splitlines()) == 1
    assert stored(tmp_path) == []


@pytest.mark.parametrize(
    "make, extra, message",
    [
        (
            _with_duplicate_header,
            [],
            "dup.csv has duplicate column header(s) 'tip_y_mm' (columns 7, 8)",
        ),
        (lambda p: p, [], "is a directory; give the CSV or Parquet file in it"),
        (
            _tiny,
            ["split=random", "test_fraction=0.5"],
            "gives 2 test and 1 train rows; a split needs ≥ 1 test and ≥ 2 train rows",
        ),
    ],
)
def test_bad_import_file(tmp_path: Path, make, extra: list[str], message: str) -> None:
    root = tmp_path / "store"
    code, out = invoke("import-data", f"file={make(tmp_path)}", f"paths.root={root}", *MAP, *extra)
    assert code == 2, out
    assert message in out and "Traceback" not in out
    assert stored(root) == []


def test_lr_schedule_does_not_depend_on_max_epochs() -> None:
    rng = np.random.default_rng(0)
    x = rng.normal(size=(200, 2))
    y = np.sin(x[:, :1]) + 0.05 * rng.normal(size=(200, 1))
    spec = BNNSpec(2, (8,), 1, noise_var=0.05**2)
    cfg = TrainConfig(max_epochs=8, batch_size=64, patience=100, progress=False, lr_decay_epochs=5)
    short = train_bnn_group(x, y, spec, cfg)
    long = train_bnn_group(x, y, spec, dataclasses.replace(cfg, max_epochs=16))
    np.testing.assert_array_equal(short.curves.train_nll, long.curves.train_nll[:8])
    stretched = train_bnn_group(
        x, y, spec, dataclasses.replace(cfg, max_epochs=16, lr_decay_epochs=None)
    )
    assert not np.array_equal(short.curves.train_nll[2:8], stretched.curves.train_nll[2:8])
    assert short.info["hit_epoch_cap"] and long.info["hit_epoch_cap"]


def test_validation_part_of_whole_groups() -> None:
    from himpc_cli.bnn.train import split_rows

    groups = np.repeat([0, 1, 2, 3], [50, 30, 40, 80])
    perm = np.random.default_rng(3).permutation(200)
    cfg = TrainConfig(val_fraction=0.3, min_val_samples=5, min_train_samples=5)
    train, val = split_rows(perm, cfg, groups)
    assert sorted(np.concatenate([train, val]).tolist()) == list(range(200))
    assert not set(groups[train]) & set(groups[val])
    assert len(val) >= 60 and set(groups[train])
    with pytest.raises(ValueError, match="at least 2 groups"):
        split_rows(perm, cfg, np.zeros(200))


@pytest.mark.slow
def test_architecture_selection_and_seed_spread(tmp_path: Path) -> None:
    train_id = imported(tmp_path, TRAIN_CSV, "split=by_trajectory", "test_patterns=[radial]")
    models = []
    for seed in (0, 1):
        code, out = invoke(
            "train-bnn",
            f"paths.root={tmp_path}",
            f"dataset={train_id}",
            *FAST,
            "bnn.kinematic.hidden_candidates=[[4],[16,16]]",
            "bnn.kinematic.learn_noise=true",
            "bnn.train.val_split=by_trajectory",
            "bnn.train.refit=true",
            f"seed={seed}",
        )
        assert code == 0, out
        assert "kinematic architecture by val NLL" in out
        models.append(last_id(out))
    manifest = json.loads((tmp_path / "models" / models[0] / "manifest.json").read_text())
    sel = manifest["architecture_selection"]["kinematic"]
    scores = {tuple(c["hidden"]): c["score"] for c in sel["candidates"]}
    assert set(scores) == {(4,), (16, 16)}
    assert scores[tuple(sel["chosen"])] == min(scores.values())
    spec = manifest["groups"]["kinematic"]["bnn"]["spec"]
    assert spec["hidden"] == sel["chosen"]
    # refit: the noise found on the held-out pattern, fixed, weights from every row
    assert not spec["learn_noise"]
    np.testing.assert_allclose(
        np.sqrt(spec["noise_var"]), manifest["refit"]["kinematic"]["noise_std"]
    )
    evals = []
    for model in models:
        code, out = invoke(
            "evaluate-model",
            f"paths.root={tmp_path}",
            f"model={model}",
            *NO_OOD,
            "gp.enabled=false",
        )
        assert code == 0, out
        evals.append(last_id(out))
    table, summary = seed_spread(ArtifactStore(tmp_path), evals)
    assert [r["seed"] for r in summary["evaluations"]] == [0, 1]
    rmse = np.asarray([r["rmse"] for r in summary["evaluations"]])
    np.testing.assert_allclose(summary["rmse_std"], rmse.std(axis=0, ddof=1))
    assert table.rows[-1][0] == "±2σ coverage min"


@pytest.mark.parametrize(
    "stage, key, schema",
    [
        ("train_bnn", "bnn", "himpc_cli.bnn.stage_config:BNNConfig"),
        ("evaluate_model", "gp", "himpc_cli.evaluation.config:GPBaselineConfig"),
        ("evaluate_model", "mlp", "himpc_cli.evaluation.mlp_ensemble:MLPEnsembleConfig"),
        ("train_bnn", "own_data", "himpc_cli.bnn.own_data_config:OwnDataSettings"),
    ],
)
def test_yaml_restates_the_schema_defaults(stage: str, key: str, schema: str) -> None:
    import importlib

    from omegaconf import OmegaConf

    from himpc_cli.hydra_bridge import compose_config, split_hydra

    module, name = schema.split(":")
    job, _ = split_hydra(compose_config(stage, []))
    assert OmegaConf.to_object(job[key]) == getattr(importlib.import_module(module), name)()


def test_import_yaml_restates_the_schema_defaults() -> None:
    from omegaconf import OmegaConf

    from himpc_cli.config.schema import ImportStageConfig
    from himpc_cli.hydra_bridge import compose_config, split_hydra

    job, _ = split_hydra(compose_config("import_data", ["file=x.csv"]))
    got = OmegaConf.to_object(job)
    expected = dataclasses.replace(ImportStageConfig(), file="x.csv", paths=got.paths)
    assert got == expected
