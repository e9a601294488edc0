"""train-bnn and evaluate-model through the real CLI: Table I outputs, determinism, and
bad input (one-line errors, exit 2, the store left untouched).

One smoke dataset is collected per module and copied into per-test stores; every stage
call goes through ``himpc_cli.cli.app`` in process (Hydra proper, as the shell would).
"""

from __future__ import annotations

import hashlib
import json
import math
import re
import shutil
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import matplotlib.image as mpimg
import numpy as np
import pandas as pd
import pytest
from cli_helpers import assert_user_error, himpc, last_line
from figure_checks import assert_figure_pair
from typer.testing import Result

from himpc_cli.store import ArtifactStore

TRAIN = ["bnn=smoke", "bnn.train.max_epochs=60", "bnn.train.patience=20"]
"""A small budget (about 2 s for the 8 networks) on which the correction clearly pays:
on the smoke budget alone (15 epochs) the corrected x/y RMSE is only ~10 % below the
approximate model's; with 60 epochs it is ~25 % below."""
PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
AXES = ["x", "y", "z"]
MOTORS = ["Roll", "Elbow 1", "Elbow 2", "Pitch", "Yaw"]
STORED_KINDS = ("datasets", "models", "evaluations")
COMPUTED_MANIFEST_KEYS = (
    "id",
    "kind",
    "schema_version",
    "created",
    "files",
    "software",
    "data_file",
    "data_sha256",
    "n_samples",
    "split",
    "columns",
    "dtypes",
    "duration_s",
)
"""Manifest keys the store computes; everything else is copied into derived datasets."""


def snapshot(root: Path) -> dict[str, tuple[str, int, int]]:
    """sha256, size, mtime of every stored artifact file (Hydra's run dirs excluded)."""
    out = {}
    for kind in STORED_KINDS:
        for path in sorted((root / kind).rglob("*")) if (root / kind).is_dir() else []:
            if path.is_file():
                stat = path.stat()
                out[str(path.relative_to(root))] = (
                    hashlib.sha256(path.read_bytes()).hexdigest(),
                    stat.st_size,
                    stat.st_mtime_ns,
                )
    return out


def derive_dataset(
    root: Path, source_id: str, new_id: str, frame: pd.DataFrame, **changes: Any
) -> str:
    """Write ``frame`` as dataset ``new_id`` with the manifest fields of ``source_id``
    (``changes`` override top-level fields)."""
    store = ArtifactStore(root)
    manifest = store.verify("datasets", source_id)
    extra = {k: v for k, v in manifest.items() if k not in COMPUTED_MANIFEST_KEYS}
    extra.update(changes)
    store.write_dataset(new_id, frame, extra)
    return new_id


def copy_store(src: Path, dst: Path, kinds: tuple[str, ...] = ("datasets",)) -> Path:
    for kind in kinds:
        if (src / kind).is_dir():
            shutil.copytree(src / kind, dst / kind)
    return dst


@dataclass
class Trained:
    root: Path
    dataset_id: str
    model_id: str
    eval_id: str
    train: Result
    evaluate: Result

    @property
    def eval_dir(self) -> Path:
        return self.root / "evaluations" / self.eval_id

    @property
    def model_dir(self) -> Path:
        return self.root / "models" / self.model_id


@pytest.fixture(scope="module")
def collected(tmp_path_factory) -> tuple[Path, str]:
    root = tmp_path_factory.mktemp("collected")
    # the default alternating link-length errors: with the all-positive set (13 mm,
    # azimuth-dependent) a smoke-size BNN does not beat the approximate model on x and y
    result = himpc("collect", "collection=smoke", f"paths.root={root}")
    assert result.exit_code == 0, result.stdout + result.stderr
    dataset_id = last_line(result)
    assert re.fullmatch(r"ds-[0-9a-f]{12}", dataset_id)
    return root, dataset_id


@pytest.fixture(scope="module")
def trained(collected, tmp_path_factory) -> Trained:
    base, dataset_id = collected
    root = copy_store(base, tmp_path_factory.mktemp("trained"))
    train = himpc("train-bnn", *TRAIN, f"paths.root={root}")
    assert train.exit_code == 0, train.stdout + train.stderr
    model_id = last_line(train)
    evaluate = himpc("evaluate-model", f"paths.root={root}")
    assert evaluate.exit_code == 0, evaluate.stdout + evaluate.stderr
    return Trained(root, dataset_id, model_id, last_line(evaluate), train, evaluate)


@pytest.fixture
def trained_copy(trained, tmp_path) -> Trained:
    """A private copy of the trained store (dataset + model), to damage or extend."""
    root = copy_store(trained.root, tmp_path / "store", ("datasets", "models"))
    return Trained(root, trained.dataset_id, trained.model_id, "", trained.train, trained.evaluate)


# --------------------------------------------------------------------------- end to end
def test_train_prints_model_id_and_writes_artifact(trained):
    assert re.fullmatch(r"md-[0-9a-f]{12}", trained.model_id)
    assert "trained 8 networks" in trained.train.stdout
    store = ArtifactStore(trained.root)
    manifest = store.verify("models", trained.model_id)
    assert manifest["lineage"] == {"dataset": trained.dataset_id}
    assert sorted(manifest["files"]) == ["dynamic.npz", "kinematic.npz"]
    assert manifest["robot"]["name"] == "micro_iges"
    # both posteriors stored; the Laplace fit's evidence summary per network
    assert manifest["default_posterior"] == "meanfield"
    for name, n_net in (("kinematic", 3), ("dynamic", 5)):
        lap = manifest["laplace"][name]
        assert len(lap["alpha"]) == n_net and all(a > 0 for a in lap["alpha"])
        assert all(0 < g < lap["n_params"] for g in lap["gamma"])
        assert manifest["groups"][name]["bnn"]["info"]["laplace"]["truncation"]
    assert "Laplace fits" in trained.train.stdout


def test_evaluate_writes_table_I_layout(trained):
    assert re.fullmatch(r"ev-[0-9a-f]{12}", trained.eval_id)
    out = trained.evaluate.stdout
    assert "Table I(a)" in out and "Table I(b)" in out and str(trained.eval_dir) in out
    names = {p.name for p in trained.eval_dir.iterdir()}
    stems = [
        "table_I_kinematic",
        "table_I_dynamic",
        "calibration_kinematic",
        "calibration_dynamic",
        "approx_model_rmse_kinematic",
    ]
    expected = {f"{s}.{ext}" for s in stems for ext in ("csv", "md", "tex")}
    expected |= {"metrics.json", "calibration.png", "predicted_vs_measured.png"}
    assert expected <= names, expected - names
    ArtifactStore(trained.root).verify("evaluations", trained.eval_id)

    metrics = json.loads((trained.eval_dir / "metrics.json").read_text())
    for stem, labels, group in (
        ("table_I_kinematic", AXES, "kinematic"),
        ("table_I_dynamic", MOTORS, "dynamic"),
        ("approx_model_rmse_kinematic", AXES, "kinematic"),
    ):
        table = pd.read_csv(trained.eval_dir / f"{stem}.csv", index_col=0)
        assert list(table.columns) == labels, stem
        paper_rows = ["Train set (paper)", "Test set (paper)"] if "table_I" in stem else []
        gp_rows = ["Test set: ARD GP baseline"] if stem == "table_I_kinematic" else []
        assert list(table.index) == ["Train set", "Test set", *paper_rows, *gp_rows], stem
        assert np.isfinite(table.to_numpy()).all()
        key = "rmse_approx" if stem.startswith("approx") else "rmse"
        # the CSV holds the metrics' floats exactly (repr)
        assert table.loc["Test set"].tolist() == metrics[group][f"{key}_test"]
        assert table.loc["Train set"].tolist() == metrics[group][f"{key}_train"]
    calib = pd.read_csv(trained.eval_dir / "calibration_kinematic.csv", index_col=0)
    assert list(calib.columns) == AXES
    assert calib.index[0].startswith("mean NLL") and len(calib) == 6  # + the GP's 2 rows
    assert "±2σ" in calib.index[2]

    for stem in stems:
        tex = (trained.eval_dir / f"{stem}.tex").read_text(encoding="utf-8")
        assert "\\begin{tabular}" in tex and "\\end{tabular}" in tex
        md = (trained.eval_dir / f"{stem}.md").read_text(encoding="utf-8")
        assert "| Test set |" in md or "coverage" in md
    assert "$\\pm$1$\\sigma$" in (trained.eval_dir / "calibration_dynamic.tex").read_text()

    for png in ("calibration.png", "predicted_vs_measured.png"):
        data = (trained.eval_dir / png).read_bytes()
        assert data.startswith(PNG_SIGNATURE), png
        image = mpimg.imread(trained.eval_dir / png)
        assert image.ndim == 3 and image.shape[0] > 100 and image.shape[1] > 100
        assert_figure_pair(trained.eval_dir, png.removesuffix(".png"))


def test_metrics_finite_calibrated_range_and_correction_pays(trained):
    metrics = json.loads((trained.eval_dir / "metrics.json").read_text())
    assert {
        "kinematic",
        "dynamic",
        "heldout",
        "selfmotion",
        "closed_loop",
        "targets",
        "posteriors",
        "nonfinite_rows_dropped",
    } <= set(metrics)
    for group, n in (("kinematic", 3), ("dynamic", 5)):
        m = metrics[group]
        for key in ("rmse_train", "rmse_test", "nll_test", "noise_std"):
            assert len(m[key]) == n and all(math.isfinite(v) for v in m[key]), (group, key)
        assert all(v > 0 for v in m["rmse_test"])
        for k in (1, 2, 3):
            assert all(0.0 <= c <= 1.0 for c in m["coverage_test"][f"{k}sigma"])
        assert all(0.0 <= c <= 1.0 for c in np.ravel(m["calibration_observed"]))
    kin = metrics["kinematic"]
    assert kin["unit"] == "mm"
    corrected, approx = np.array(kin["rmse_test"]), np.array(kin["rmse_approx_test"])
    # what the BNN correction buys, on every axis (approximate model ~1.3/1.1/2.6 mm)
    assert (corrected < 0.9 * approx).all(), (corrected, approx)
    assert (np.array(kin["rmse_train"]) < np.array(kin["rmse_approx_train"])).all()


# --------------------------------------------------------------------------- determinism
def test_retraining_reuses_the_model(trained):
    before = snapshot(trained.root)
    again = himpc("train-bnn", *TRAIN, f"paths.root={trained.root}")
    assert again.exit_code == 0, again.stderr
    assert last_line(again) == trained.model_id
    assert f"model {trained.model_id} exists: reused (nothing computed)" in again.stdout
    assert snapshot(trained.root) == before


def test_training_is_bitwise_reproducible_across_stores(trained, collected, tmp_path):
    other = copy_store(collected[0], tmp_path / "other")
    result = himpc("train-bnn", *TRAIN, f"paths.root={other}")
    assert result.exit_code == 0, result.stderr
    assert last_line(result) == trained.model_id
    assert "reused" not in result.stdout
    for name in ("kinematic.npz", "dynamic.npz"):
        assert (other / "models" / trained.model_id / name).read_bytes() == (
            trained.model_dir / name
        ).read_bytes(), name


# --------------------------------------------------------------------------- bad data
def test_nan_in_a_used_column_names_column_and_rows(collected, tmp_path):
    base, dataset_id = collected
    root = copy_store(base, tmp_path / "store")
    frame, _ = ArtifactStore(root).load_dataset(dataset_id)
    train_rows = np.flatnonzero(frame["split"].to_numpy() == "train")
    bad = [int(train_rows[10]), int(train_rows[40])]
    assert bad[0] != 10  # a test row precedes it: positions in the split != dataset rows
    frame.loc[bad, "theta_2"] = np.nan
    nan_id = derive_dataset(root, dataset_id, "ds-nan000000001", frame)
    before = snapshot(root)
    result = himpc("train-bnn", "bnn=smoke", f"dataset={nan_id}", f"paths.root={root}")
    line = assert_user_error(result, "theta_2", "NaN", nan_id, "drop_nonfinite")
    rows = re.search(r"first rows \[([\d, ]+)\]", line)
    assert rows is not None, line
    assert [int(r) for r in rows.group(1).split(",")] == bad, line
    assert snapshot(root) == before

    ok = himpc(
        "train-bnn", "bnn=smoke", f"dataset={nan_id}", "drop_nonfinite=true", f"paths.root={root}"
    )
    assert ok.exit_code == 0, ok.stderr
    model = ArtifactStore(root).verify("models", last_line(ok))
    assert model["lineage"]["dataset"] == nan_id
    assert {k: v for k, v in snapshot(root).items() if k in before} == before


def test_too_few_samples_for_the_split(collected, tmp_path):
    base, dataset_id = collected
    root = copy_store(base, tmp_path / "store")
    frame, _ = ArtifactStore(root).load_dataset(dataset_id)
    tiny = derive_dataset(root, dataset_id, "ds-tiny00000001", frame.iloc[:10].copy())
    before = snapshot(root)
    result = himpc("train-bnn", "bnn=smoke", f"dataset={tiny}", f"paths.root={root}")
    assert_user_error(result, "bnn.kinematic", "too few samples", "need at least")
    assert snapshot(root) == before
    assert not (root / "models").exists()


def test_failed_laplace_fit_is_one_line_and_stores_nothing(collected, tmp_path):
    base, _ = collected
    root = copy_store(base, tmp_path / "store")
    before = snapshot(root)
    result = himpc(
        "train-bnn",
        "bnn=smoke",
        "bnn.laplace.max_iterations=1",
        "bnn.laplace.tolerance=1e-15",
        f"paths.root={root}",
    )
    assert_user_error(result, "bnn.kinematic", "laplace fit of network", "did not converge")
    assert snapshot(root) == before
    assert not (root / "models").exists()


@pytest.mark.parametrize("damage", ["missing", "flipped"])
def test_damaged_weight_file_is_named(trained_copy, damage):
    root, model_id = trained_copy.root, trained_copy.model_id
    weights = root / "models" / model_id / "kinematic.npz"
    if damage == "missing":
        weights.unlink()
    else:
        data = bytearray(weights.read_bytes())
        for i in range(200, 264):
            data[i] ^= 0xFF
        weights.chmod(0o644)
        weights.write_bytes(bytes(data))
    before = snapshot(root)
    result = himpc("evaluate-model", f"model={model_id}", f"paths.root={root}")
    assert_user_error(result, str(weights), "missing" if damage == "missing" else "corrupt")
    assert snapshot(root) == before
    assert not (root / "evaluations").exists()


def test_unreadable_weight_file_with_matching_checksum_is_named(trained_copy):
    root, model_id = trained_copy.root, trained_copy.model_id
    folder = root / "models" / model_id
    weights = folder / "kinematic.npz"
    data = weights.read_bytes()[: weights.stat().st_size // 2]  # truncated zip
    weights.chmod(0o644)
    weights.write_bytes(data)
    manifest_path = folder / "manifest.json"
    manifest = json.loads(manifest_path.read_text())
    manifest["files"]["kinematic.npz"] = {
        "sha256": hashlib.sha256(data).hexdigest(),
        "bytes": len(data),
    }
    manifest_path.chmod(0o644)
    manifest_path.write_text(json.dumps(manifest, indent=2) + "\n")
    result = himpc("evaluate-model", f"model={model_id}", f"paths.root={root}")
    assert_user_error(result, str(weights), "unreadable")


def test_unknown_model_id_and_empty_store(trained, tmp_path):
    before = snapshot(trained.root)
    result = himpc("evaluate-model", "model=md-000000000000", f"paths.root={trained.root}")
    assert_user_error(result, "md-000000000000", str(trained.root / "models"))
    assert snapshot(trained.root) == before

    empty = tmp_path / "empty"
    result = himpc("evaluate-model", "model=latest", f"paths.root={empty}")
    assert_user_error(result, "latest", str(empty / "models"))
    assert not (empty / "models").exists() and not (empty / "evaluations").exists()

    result = himpc("train-bnn", "bnn=smoke", f"paths.root={empty}")
    assert_user_error(result, "latest", str(empty / "datasets"))


def test_dataset_of_another_robot_is_refused(trained_copy):
    root = trained_copy.root
    store = ArtifactStore(root)
    frame, manifest = store.load_dataset(trained_copy.dataset_id)
    robot = {**manifest["robot"], "name": "other_arm"}
    other = derive_dataset(root, trained_copy.dataset_id, "ds-other0000001", frame, robot=robot)
    before = snapshot(root)
    result = himpc(
        "evaluate-model", f"model={trained_copy.model_id}", f"dataset={other}", f"paths.root={root}"
    )
    assert_user_error(result, "'other_arm'", "'micro_iges'", other, trained_copy.model_id)
    assert snapshot(root) == before


def test_dataset_missing_a_trained_column_is_refused(trained_copy):
    root = trained_copy.root
    frame, _ = ArtifactStore(root).load_dataset(trained_copy.dataset_id)
    fewer = derive_dataset(
        root, trained_copy.dataset_id, "ds-nocol00000001", frame.drop(columns=["theta_4"])
    )
    result = himpc(
        "evaluate-model", f"model={trained_copy.model_id}", f"dataset={fewer}", f"paths.root={root}"
    )
    assert_user_error(result, "theta_4", trained_copy.model_id)


# --------------------------------------------------------------------------- bad config
BAD_BNN = [
    ("bnn.kinematic.hidden=[0]", "bnn.kinematic.hidden[0]"),
    ("bnn.dynamic.hidden=[20,-3]", "bnn.dynamic.hidden[1]"),
    ("bnn.train.val_fraction=1.5", "bnn.train.val_fraction"),
    ("bnn.train.val_fraction=0", "bnn.train.val_fraction"),
    ("bnn.kinematic.noise_std=-1", "bnn.kinematic.noise_std"),
    ("bnn.kinematic.noise_std=inf", "bnn.kinematic.noise_std"),
    ("bnn.dynamic.prior_precision=0", "bnn.dynamic.prior_precision"),
    ("bnn.kinematic.rho_init=nan", "bnn.kinematic.rho_init"),
    ("bnn.train.max_epochs=0", "bnn.train.max_epochs"),
    ("bnn.train.batch_size=-4", "bnn.train.batch_size"),
    ("bnn.train.patience=0", "bnn.train.patience"),
    ("bnn.train.lr=0", "bnn.train.lr"),
    ("bnn.train.lr_final=-1e-3", "bnn.train.lr_final"),
    ("bnn.train.min_delta=-0.1", "bnn.train.min_delta"),
    ("bnn.kinematic.inputs=['theta_(']", "bnn.kinematic.inputs[0]"),
    ("bnn.dynamic.targets=['tau_\\d+','[']", "bnn.dynamic.targets[1]"),
    ("bnn.kinematic.foo=1", "bnn.kinematic.foo"),
    ("bnn.kinematic.hidden=[1.5]", "bnn.kinematic.hidden"),
]


@pytest.mark.parametrize(("override", "field"), BAD_BNN)
def test_bad_bnn_config_is_one_line_naming_the_field(collected, tmp_path, override, field):
    root = copy_store(collected[0], tmp_path / "store")
    before = snapshot(root)
    result = himpc("train-bnn", "bnn=smoke", override, f"paths.root={root}")
    assert_user_error(result, f"{field}")
    assert snapshot(root) == before
    assert not (root / "hydra").exists()  # rejected before Hydra ran anything


def test_bnn_validator_accepts_shipped_configs_and_disabled_group():
    from himpc_cli.config.validate import validate_config
    from himpc_cli.hydra_bridge import compose_config, split_hydra

    for overrides in (
        [],
        ["bnn=smoke"],
        ["bnn=micro_iges_real"],
        ["bnn.dynamic.targets=[]", "bnn.kinematic.noise_std=0.001", "bnn.kinematic.hidden=[]"],
    ):
        job, _ = split_hydra(compose_config("train_bnn", overrides))
        validate_config(job)
