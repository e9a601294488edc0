"""Own data without silent defaults (issue 28 items 1, 4, 6): the tip noise given,
estimated from repeated postures or learned; the paper's tests off on imported data; no
test retraining on the evaluation data; ``columns.motors`` as a pattern."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

import himpc_cli.evaluation.heldout as heldout_module
from himpc_cli.bnn.stage_config import NetworkGroupConfig
from himpc_cli.cli import app
from himpc_cli.collection.import_noise import pooled_std, repeat_groups
from himpc_cli.config.schema import EvaluateModelStageConfig
from himpc_cli.errors import UserError
from himpc_cli.evaluation.paper_tests import paper_tests
from himpc_cli.models.noise import choose_noise
from himpc_cli.store import ArtifactStore

runner = CliRunner()
DATA = Path(__file__).parent / "data"
TRAIN_CSV = DATA / "continuum_train.csv"
VAL_CSV = DATA / "continuum_validation.csv"
MAP = [
    "robot_name=sim_continuum",
    "columns.motors=[servo_1_mm,servo_2_mm,servo_3_mm]",
    "columns.tip=[tip_x_mm,tip_y_mm,tip_z_mm]",
    "columns.pattern=pattern",
    "units.motor=length",
    "units.length_to_m=0.001",
]
NO_PATTERN = [m for m in MAP if not m.startswith("columns.pattern")]
FAST = [
    "bnn=smoke",
    "bnn.train.max_epochs=30",
    "bnn.train.lr_decay_epochs=30",
    "own_data.mode=off",  # the paper's settings: these tests are about other options
]
LEAN = [*FAST, "bnn.laplace.enabled=false"]
"""Training for the evaluation tests: no Laplace posterior to fit, evaluate and refit."""
SIGMA_MM = np.array([2.0, 1.0, 0.3])
"""The known tip noise of the synthetic repeats file, per axis [mm]."""


def invoke(*args: str) -> tuple[int, str]:
    result = runner.invoke(app, list(args))
    return result.exit_code, result.output


def last_id(output: str) -> str:
    return output.strip().splitlines()[-1]


def imported(root: Path, file: Path, *extra: str, mapping: list[str] = MAP) -> str:
    code, out = invoke("import-data", f"file={file}", f"paths.root={root}", *mapping, *extra)
    assert code == 0, out
    return last_id(out)


def manifest_of(root: Path, kind: str, artifact: str) -> dict:
    return json.loads((root / kind / artifact / "manifest.json").read_text())


def stored(root: Path) -> list[str]:
    kinds = ("datasets", "models", "evaluations")
    return [p.name for k in kinds for p in (root / k).glob("*-*")] if root.exists() else []


def repeats_file(path: Path, groups: int = 150, repeats: int = 5, single: int = 300) -> Path:
    """Tendon postures [mm], ``groups`` of them logged ``repeats`` times each and ``single``
    once, with a smooth tip [mm] plus Gaussian noise of std ``SIGMA_MM`` per axis."""
    rng = np.random.default_rng(7)
    postures = np.vstack(
        [
            np.repeat(rng.uniform(-3, 3, (groups, 3)), repeats, axis=0),
            rng.uniform(-3, 3, (single, 3)),
        ]
    )
    postures = postures[rng.permutation(len(postures))]
    tip = np.column_stack(
        [
            10 * np.sin(postures[:, 0] / 3),
            10 * np.cos(postures[:, 1] / 3),
            100 + postures.sum(axis=1),
        ]
    )
    tip += rng.normal(0.0, SIGMA_MM, tip.shape)
    table = pd.DataFrame(
        {
            **{f"servo_{i + 1}_mm": postures[:, i] for i in range(3)},
            **{f"tip_{a}_mm": tip[:, k] for k, a in enumerate("xyz")},
        }
    )
    file = path / "repeats.csv"
    table.to_csv(file, index=False, float_format="%.6f")
    return file


def test_repeat_groups_exact_jittered_and_chained() -> None:
    rng = np.random.default_rng(0)
    base = rng.uniform(size=(4, 3))
    postures = np.vstack(
        [
            np.repeat(base[:2], 3, axis=0),  # exact repeats: 2 groups of 3
            base[2] + [[0, 0, 0], [4e-4, -4e-4, 0]],  # within 1e-3 on every motor
            base[3],  # alone
            np.linspace(0, 1, 200)[:, None] * [1.0, 1.0, 1.0] + 5,  # a slow motion, not a repeat
        ]
    )
    labels = repeat_groups(postures, 1e-3)
    assert labels[:6].tolist() == [0, 0, 0, 1, 1, 1]
    assert labels[6] == labels[7] == 2 and labels[8] == -1
    assert (labels[9:] == -1).all()
    tips = rng.normal(size=(len(postures), 3))
    found = pooled_std(tips, labels, min_dof=1)
    assert (found.n_groups, found.n_rows, found.dof) == (3, 8, 5)
    assert pooled_std(tips, labels, min_dof=6).std is None  # too few degrees of freedom


def test_known_noise_estimated_within_10_percent(tmp_path: Path) -> None:
    dataset = imported(tmp_path, repeats_file(tmp_path), "split=none", mapping=NO_PATTERN)
    manifest = manifest_of(tmp_path, "datasets", dataset)
    source = manifest["noise_sources"]["tip_position_std"]
    assert source["source"] == "repeats"
    assert (source["groups"], source["rows"], source["dof"]) == (150, 750, 600)
    estimate = np.asarray(manifest["noise"]["tip_position_std"]) * 1e3
    np.testing.assert_allclose(estimate, SIGMA_MM, rtol=0.10)
    code, out = invoke("train-bnn", f"paths.root={tmp_path}", f"dataset={dataset}", *FAST)
    assert code == 0, out
    line = next(x for x in out.splitlines() if x.startswith("kinematic noise σ:"))
    assert "fixed, from dataset" in line and "estimated at import from 150 repeated" in line
    spec = manifest_of(tmp_path, "models", last_id(out))["groups"]["kinematic"]["bnn"]["spec"]
    assert not spec["learn_noise"]
    np.testing.assert_allclose(np.sqrt(spec["noise_var"]), estimate * 1e-3)


@pytest.mark.parametrize(
    "extra, source, learned",
    [
        ([], "learn", True),  # the file has no repeated postures
        (["noise.tip_position_std_xyz=[3.5e-3,5.2e-3,3.5e-4]"], "given", False),
    ],
)
def test_noise_given_or_learned_never_a_default(
    tmp_path: Path, extra: list[str], source: str, learned: bool
) -> None:
    dataset = imported(tmp_path, TRAIN_CSV, "split=none", *extra)
    manifest = manifest_of(tmp_path, "datasets", dataset)
    assert manifest["noise_sources"]["tip_position_std"]["source"] == source
    assert manifest["noise"]["motor_torque_std"] is None  # never the simulation's
    if learned:
        assert manifest["noise"]["tip_position_std"] is None
    code, out = invoke("train-bnn", f"paths.root={tmp_path}", f"dataset={dataset}", *FAST)
    assert code == 0, out
    lines = [x for x in out.splitlines() if x.startswith("kinematic noise σ:")]
    assert len(lines) == 1
    model = manifest_of(tmp_path, "models", last_id(out))
    spec = model["groups"]["kinematic"]["bnn"]["spec"]
    assert spec["learn_noise"] is learned and model["noise"]["kinematic"]["learned"] is learned
    std = np.asarray(model["noise"]["kinematic"]["std"])  # after training, m
    if learned:
        assert "learned in training" in lines[0] and "no repeated postures" in lines[0]
        assert not np.allclose(std, 1e-4)
    else:
        assert "fixed, from dataset" in lines[0] and "given at import" in lines[0]
        np.testing.assert_allclose(std, [3.5e-3, 5.2e-3, 3.5e-4])


def test_repeats_not_searched_when_told(tmp_path: Path) -> None:
    dataset = imported(
        tmp_path,
        repeats_file(tmp_path),
        "split=none",
        "noise.from_repeats=false",
        mapping=NO_PATTERN,
    )
    manifest = manifest_of(tmp_path, "datasets", dataset)
    assert manifest["noise"]["tip_position_std"] is None
    assert manifest["noise_sources"]["tip_position_std"]["source"] == "learn"


def test_paper_tests_off_on_imported_data_with_a_note(tmp_path: Path) -> None:
    train = imported(tmp_path, TRAIN_CSV, "split=none")
    val = imported(tmp_path, VAL_CSV, "split=none")
    code, out = invoke("train-bnn", f"paths.root={tmp_path}", f"dataset={train}", *LEAN)
    assert code == 0, out
    # the defaults: heldout.trajectory=2 and selfmotion.enabled=true, paper_tests=auto
    code, out = invoke(
        "evaluate-model", f"paths.root={tmp_path}", f"dataset={val}", "gp.enabled=false"
    )
    assert code == 0, out
    notes = [x for x in out.splitlines() if x.startswith("note: ")]
    assert notes == [
        "note: the paper's held-out-curve and self-motion tests are off on imported data; "
        "paper_tests=on runs them"
    ]
    folder = tmp_path / "evaluations" / last_id(out)
    metrics = json.loads((folder / "metrics.json").read_text())
    assert metrics["heldout"] is None and metrics["selfmotion"] is None
    assert metrics["paper_tests"] == {"mode": "auto", "run": False, "note": notes[0]}
    assert not (folder / "heldout_kinematic.csv").exists()
    targets = (folder / "targets.md").read_text()
    assert "issue" not in targets and "Table I" not in targets and "evaluation set" in targets
    assert "Table I(a)" not in out and "held-out curve" not in targets
    code, again = invoke(
        "evaluate-model", f"paths.root={tmp_path}", f"dataset={val}", "gp.enabled=false"
    )
    assert code == 0 and "reused (nothing computed)" in again and notes[0] in again


def test_paper_tests_decision() -> None:
    opts = EvaluateModelStageConfig()
    collected, imported_data = {"source": "simulation"}, {"source": "file"}
    for mode, manifests, run in [
        ("auto", [collected, collected], True),
        ("auto", [collected, imported_data], False),
        ("on", [imported_data, imported_data], True),
        ("off", [collected, collected], False),
    ]:
        opts.paper_tests = mode
        effective, decision = paper_tests(opts, manifests)
        assert decision["run"] is run
        assert (effective.heldout.trajectory is not None) is run
        assert effective.selfmotion.enabled is run
        assert (decision["note"] is None) is run


def test_heldout_never_retrains_on_the_evaluation_data(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Asked for (paper_tests=on) on a model evaluated on another file with patterns, the
    held-out curve retrains on the model's training file only."""
    val = pd.read_csv(VAL_CSV)
    val["pattern"] = np.repeat(["rose_a", "rose_b", "rose_c"], -(-len(val) // 3))[: len(val)]
    val_file = tmp_path / "val3.csv"
    val.to_csv(val_file, index=False)
    train = imported(tmp_path, TRAIN_CSV, "split=none")
    evaluation = imported(tmp_path, val_file, "split=none")
    code, out = invoke("train-bnn", f"paths.root={tmp_path}", f"dataset={train}", *LEAN)
    assert code == 0, out
    seen: list[np.ndarray] = []
    original = heldout_module.train_bnn_group

    def recording(x: np.ndarray, *args, **kwargs):
        seen.append(np.asarray(x))
        return original(x, *args, **kwargs)

    monkeypatch.setattr(heldout_module, "train_bnn_group", recording)
    code, out = invoke(
        "evaluate-model",
        f"paths.root={tmp_path}",
        f"dataset={evaluation}",
        "paper_tests=on",
        "heldout.trajectory=1",
        "selfmotion.enabled=false",
        "gp.enabled=false",
    )
    assert code == 0, out
    assert len(seen) == 1
    store = ArtifactStore(tmp_path)
    train_frame, _ = store.load_dataset(train)
    eval_frame, _ = store.load_dataset(evaluation)
    motors = [f"theta_{i}" for i in range(3)]
    expected = train_frame.loc[train_frame["trajectory"] != 1, motors].to_numpy()
    np.testing.assert_array_equal(seen[0], expected)
    eval_rows = {tuple(r) for r in eval_frame[motors].to_numpy()}
    assert not any(tuple(r) in eval_rows for r in seen[0])
    metrics = json.loads((tmp_path / "evaluations" / last_id(out) / "metrics.json").read_text())
    assert metrics["heldout"]["train_trajectories"] == [0, 2]
    assert metrics["heldout"]["n_test"] == int((train_frame["trajectory"] == 1).sum())


def test_columns_motors_pattern(tmp_path: Path) -> None:
    explicit = ArtifactStore(tmp_path).load_dataset(imported(tmp_path, TRAIN_CSV, "split=none"))
    pattern = [m for m in MAP if not m.startswith("columns.motors")]
    dataset = imported(
        tmp_path, TRAIN_CSV, "split=none", "columns.motors=[servo_.*]", mapping=pattern
    )
    frame, manifest = ArtifactStore(tmp_path).load_dataset(dataset)
    assert manifest["robot"]["motor_names"] == ["servo_1_mm", "servo_2_mm", "servo_3_mm"]
    assert manifest["column_aliases"]["servo_3_mm"] == "theta_2"
    for i in range(3):
        np.testing.assert_array_equal(frame[f"theta_{i}"], explicit[0][f"theta_{i}"])


@pytest.mark.parametrize(
    "extra, message",
    [
        (["columns.motors=[motor_.*]"], "columns.motors: no column of continuum_train.csv matches"),
        (["columns.motors=['servo_[1']"], "is neither a column of continuum_train.csv nor a valid"),
        (
            ["columns.motors=[servo_.*]", "columns.torques=[servo_1_mm]"],
            "columns.motors and columns.torques: column 'servo_1_mm' is mapped twice",
        ),
    ],
)
def test_columns_pattern_bad(tmp_path: Path, extra: list[str], message: str) -> None:
    pattern = [m for m in MAP if not m.startswith("columns.motors")]
    code, out = invoke(
        "import-data", f"file={TRAIN_CSV}", f"paths.root={tmp_path}", *pattern, *extra
    )
    assert code == 2, out
    assert message in out and "Traceback" not in out
    assert len(out.strip().splitlines()) == 1
    assert stored(tmp_path) == []


def test_choose_noise_by_origin() -> None:
    group = NetworkGroupConfig()
    collected = {"id": "ds-c", "source": "simulation", "noise": {"tip_position_std": 1e-4}}
    choice = choose_noise("kinematic", group, collected, 3)
    assert (choice.std, choice.learn) == (1e-4, False)
    assert "noise config of its collection" in choice.origin
    learn = {"tip_position_std": {"source": "learn", "rows_searched": "file", "groups": 0}}
    imported_data = {
        "id": "ds-i",
        "source": "file",
        "noise": {"tip_position_std": None},
        "noise_sources": learn,
    }
    choice = choose_noise("kinematic", group, imported_data, 3)
    assert (choice.std, choice.learn, choice.var) == (None, True, None)
    assert "no repeated postures in the file" in choice.origin
    fixed = NetworkGroupConfig(noise_std=2e-3)
    assert choose_noise("kinematic", fixed, imported_data, 3).origin == "bnn.kinematic.noise_std"
    silent = {"id": "ds-o", "source": "file", "noise": {"tip_position_std": None}}
    with pytest.raises(UserError, match="records no positive noise"):
        choose_noise("kinematic", group, silent, 3)
    per_axis = {**collected, "noise": {"tip_position_std": [1e-3, 2e-3]}}
    with pytest.raises(UserError, match="has 2 values for 3 outputs"):
        choose_noise("kinematic", group, per_axis, 3)
