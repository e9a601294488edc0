"""evaluate-model's out-of-distribution tests (held-out curve, self-motion, closed loop),
its targets, its handling of bad requests and NaN rows, and its RMSE / coverage checked
against an independent plain-numpy recomputation and a well-specified synthetic model.

One smoke dataset, model and short track run per module (about 20 s in all).
"""

from __future__ import annotations

import hashlib
import json
import shutil
from dataclasses import dataclass
from pathlib import Path
from statistics import NormalDist

import numpy as np
import pandas as pd
import pytest
from cli_helpers import assert_user_error, himpc, last_line
from figure_checks import assert_figure_pair

from himpc_cli.bnn import BNNSpec, TrainConfig, TrainedBNN, TrainingCurves
from himpc_cli.config.schema import EvaluateModelStageConfig
from himpc_cli.errors import UserError
from himpc_cli.evaluation.config import HeldoutConfig, SelfMotionConfig
from himpc_cli.evaluation.heldout import check_heldout
from himpc_cli.evaluation.selfmotion import null_basis, self_motion_scans
from himpc_cli.evaluation.stats import PostureDistance, spearman
from himpc_cli.evaluation.targets import evaluate_targets
from himpc_cli.models.artifact import LearnedGroup, write_model
from himpc_cli.models.columns import GroupColumns
from himpc_cli.robot.config import RobotConfig
from himpc_cli.robot.model import RobotModel
from himpc_cli.stages.evaluate_model import evaluation_identity
from himpc_cli.store import ArtifactStore, content_id

TRAIN = ["bnn=smoke", "bnn.train.max_epochs=60", "bnn.train.patience=20"]
FAST = ["heldout.trajectory=null", "selfmotion.enabled=false"]
"""Table I only (no retraining, no scans): for the cheap variants."""
SM_SMALL = ["selfmotion.n_postures=4", "selfmotion.length=3", "selfmotion.step=0.5"]
PNG = b"\x89PNG\r\n\x1a\n"


@dataclass
class Evaluated:
    root: Path
    dataset_id: str
    model_id: str
    run_id: str
    eval_id: str
    stdout: str

    @property
    def folder(self) -> Path:
        return self.root / "evaluations" / self.eval_id

    def metrics(self) -> dict:
        return json.loads((self.folder / "metrics.json").read_text())


def ok(result) -> str:
    assert result.exit_code == 0, result.stdout + result.stderr
    return last_line(result)


def snapshot(root: Path) -> dict[str, str]:
    return {
        str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
        for kind in ("datasets", "models", "runs", "evaluations")
        if (root / kind).is_dir()
        for p in sorted((root / kind).rglob("*"))
        if p.is_file()
    }


@pytest.fixture(scope="module")
def evaluated(tmp_path_factory) -> Evaluated:
    root = tmp_path_factory.mktemp("ood") / "store"
    dataset_id = ok(himpc("collect", "collection=smoke", f"paths.root={root}"))
    model_id = ok(himpc("train-bnn", *TRAIN, f"paths.root={root}"))
    run_id = ok(
        himpc("track", "controller=pinv", "path=circle", "path.duration=3", f"paths.root={root}")
    )
    result = himpc("evaluate-model", *SM_SMALL, "runs=[latest]", f"paths.root={root}")
    return Evaluated(root, dataset_id, model_id, run_id, ok(result), result.stdout)


@pytest.fixture
def private(evaluated, tmp_path) -> Evaluated:
    """A copy of the store without evaluations, to extend or damage."""
    root = tmp_path / "store"
    for kind in ("datasets", "models", "runs"):
        shutil.copytree(evaluated.root / kind, root / kind)
    return Evaluated(root, evaluated.dataset_id, evaluated.model_id, evaluated.run_id, "", "")


# --------------------------------------------------------------------------- outputs
@pytest.mark.slow  # the module's evaluated fixture (a full evaluation) runs in CI's slow list
def test_every_test_writes_tables_figures_and_metrics(evaluated):
    names = {p.name for p in evaluated.folder.iterdir()}
    for stem in (
        "heldout_kinematic",
        "selfmotion_meanfield",
        "closedloop",
        "targets",
        "posteriors_kinematic",
        "table_I_kinematic",
    ):
        assert {f"{stem}.{ext}" for ext in ("csv", "md", "tex")} <= names, stem
    for png in ("heldout_calibration.png", "selfmotion.png", "closedloop.png"):
        assert (evaluated.folder / png).read_bytes().startswith(PNG), png
        assert_figure_pair(evaluated.folder, png.removesuffix(".png"))
    m = evaluated.metrics()
    # train-bnn fits both posteriors; every test reports each of them
    assert m["posteriors"]["available"] == ["meanfield", "laplace"]
    for part in (m["heldout"], m["selfmotion"], m["closed_loop"][evaluated.run_id]):
        assert set(part["posteriors"]) == {"meanfield", "laplace"}
    assert {r["posterior"] for r in m["targets"]} == {"meanfield", "laplace"}
    assert (evaluated.folder / "selfmotion_laplace.csv").is_file()
    held = m["heldout"]
    assert held["trajectory"] == 2 and held["train_trajectories"] == [0, 1]
    assert held["n_test"] > 0 and held["n_train"] > 0
    cov = held["posteriors"]["meanfield"]["coverage"]
    assert all(0 <= c <= 1 for k in (1, 2, 3) for c in cov[f"{k}sigma"])
    sm = m["selfmotion"]
    assert sm["n_scans"] == 4 and sm["max_true_tip_drift_m"] < 1e-8
    assert all(-3 - 1e-6 <= a <= 0 <= b <= 3 + 1e-6 for a, b in sm["scan_length_data_std"])
    assert sum(b["n"] for b in sm["posteriors"]["meanfield"]["bins"]) == sm["n_points"]
    run = m["closed_loop"][evaluated.run_id]
    assert run["n_steps"] > 5 and run["model"] == evaluated.model_id
    mf = run["posteriors"]["meanfield"]
    # the run logged P̃(θ) of the same model at the same θ: reading θ back reproduces it
    assert mf["max_abs_diff_to_logged_prediction_m"] < 1e-12
    assert mf["sigma_median_mm"] > 0 and mf["ratio_median"] > 0
    assert set(m["timings"]) == {"heldout_s", "selfmotion_s", "closed_loop_s"}
    assert m["nonfinite_rows_dropped"] == {"kinematic": 0, "dynamic": 0}


@pytest.mark.slow  # the module's evaluated fixture (a full evaluation) runs in CI's slow list
def test_targets_printed_and_stored(evaluated):
    rows = evaluated.metrics()["targets"]
    targets = [r["target"] for r in rows]
    assert any(t.startswith("held-out curve ±2σ coverage") for t in targets)
    assert any(t.startswith("self-motion Spearman") for t in targets)
    assert any(t.startswith("runs Spearman") for t in targets)
    assert all(r["holds"] in (True, False, None) for r in rows)
    held = next(r for r in rows if r["target"].startswith("held-out"))
    cov = evaluated.metrics()["heldout"]["posteriors"]["meanfield"]["coverage"]["2sigma"]
    assert held["measured"] == cov and held["holds"] == all(c >= 0.9 for c in cov)
    assert "Calibration targets" in evaluated.stdout and "holds" in evaluated.stdout
    table = pd.read_csv(evaluated.folder / "targets.csv")
    assert list(table.columns) == ["target", "posterior", "measured", "holds"]
    assert len(table) == len(rows)


# --------------------------------------------------------------- independent recompute
def _swish(z: np.ndarray) -> np.ndarray:
    return z / (1.0 + np.exp(-z))


def _swish_grad(z: np.ndarray) -> np.ndarray:
    s = 1.0 / (1.0 + np.exp(-z))
    return s + z * s * (1.0 - s)


def numpy_predictive(npz: Path, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Mean and linearised variance (N, E) of a stored group, re-derived with numpy only:
    forward pass at the posterior mean, backward pass for dy/dw, var = β⁻¹ + Σ g² σ_w²."""
    with np.load(npz, allow_pickle=False) as data:
        a = {k: data[k] for k in data.files}
    n_layers = len([k for k in a if k.endswith(".w_mu")])
    xn = (x - a["norm.x_mean"]) / a["norm.x_std"]
    n_net = a["noise_var"].shape[0]
    mean = np.empty((len(x), n_net))
    var = np.empty_like(mean)
    for e in range(n_net):
        hs, zs, h = [xn], [], xn
        for i in range(n_layers):
            z = h @ a[f"layer{i}.w_mu"][e] + a[f"layer{i}.b_mu"][e]
            zs.append(z)
            if i < n_layers - 1:
                h = _swish(z)
                hs.append(h)
        delta = np.ones_like(zs[-1])  # dy/dz of the last layer, (N, 1)
        epi = np.zeros(len(x))
        for i in range(n_layers - 1, -1, -1):
            gw = hs[i][:, :, None] * delta[:, None, :]  # dy/dW_i, (N, fi, fo)
            epi += np.sum(gw**2 * a[f"layer{i}.w_sigma"][e] ** 2, axis=(1, 2))
            epi += np.sum(delta**2 * a[f"layer{i}.b_sigma"][e] ** 2, axis=1)
            if i > 0:
                delta = (delta @ a[f"layer{i}.w_mu"][e].T) * _swish_grad(zs[i - 1])
        ys = a["norm.y_std"][e]
        mean[:, e] = zs[-1][:, 0] * ys + a["norm.y_mean"][e]
        var[:, e] = epi * ys**2 + a["noise_var"][e]
    return mean, var


@pytest.mark.slow  # the module's evaluated fixture (a full evaluation) runs in CI's slow list
def test_rmse_and_coverage_recomputed_independently(evaluated):
    model_dir = evaluated.root / "models" / evaluated.model_id
    cols = json.loads((model_dir / "manifest.json").read_text())["groups"]["kinematic"]["columns"]
    frame, _ = ArtifactStore(evaluated.root).load_dataset(evaluated.dataset_id)
    test = frame[frame["split"] == "test"]
    mean, var = numpy_predictive(model_dir / "kinematic.npz", test[cols["inputs"]].to_numpy(float))
    pred = mean + test[cols["baseline"]].to_numpy(float)
    err = test[cols["targets"]].to_numpy(float) - pred
    rmse_mm = np.sqrt(np.mean(err**2, axis=0)) * 1e3
    table = pd.read_csv(evaluated.folder / "table_I_kinematic.csv", index_col=0)
    np.testing.assert_allclose(table.loc["Test set"].to_numpy(float), rmse_mm, rtol=1e-9)
    calib = pd.read_csv(evaluated.folder / "calibration_kinematic.csv", index_col=0)
    m = evaluated.metrics()["kinematic"]
    for k in (1, 2, 3):
        observed = np.mean(np.abs(err) <= k * np.sqrt(var), axis=0)
        np.testing.assert_allclose(calib.iloc[k].to_numpy(float), observed, atol=1e-12)
        np.testing.assert_allclose(m["coverage_test"][f"{k}sigma"], observed, atol=1e-12)
    nll = np.mean(0.5 * np.log(2 * np.pi * var) + err**2 / (2 * var), axis=0)
    np.testing.assert_allclose(m["nll_test"], nll, rtol=1e-9)


def _linear_gaussian_store(root: Path, n: int = 4000, seed: int = 1) -> str:
    """A dataset drawn from a linear-Gaussian model and that very model as the 'trained'
    BNN (no hidden layer, mean-field weights): its linearised predictive is exact, so every
    coverage must be nominal up to sampling error. Returns the model id."""
    rng = np.random.default_rng(seed)
    n_in, n_out = 2, 3
    w_mu = rng.normal(size=(n_out, n_in, 1))
    w_sigma = np.full((n_out, n_in, 1), 0.4)
    b_mu = rng.normal(size=(n_out, 1))
    b_sigma = np.full((n_out, 1), 0.2)
    noise_var = np.full(n_out, 0.05**2)
    x = rng.normal(size=(n, n_in))
    # every sample draws its own weights: y_n is exactly N(predictive mean, variance)
    w = w_mu[None, :, :, 0] + w_sigma[None, :, :, 0] * rng.normal(size=(n, n_out, n_in))
    b = b_mu[None, :, 0] + b_sigma[None, :, 0] * rng.normal(size=(n, n_out))
    y = np.einsum("noi,ni->no", w, x) + b + np.sqrt(noise_var) * rng.normal(size=(n, n_out))
    frame = pd.DataFrame(
        {
            "u_0": x[:, 0],
            "u_1": x[:, 1],
            "p_x": y[:, 0],
            "p_y": y[:, 1],
            "p_z": y[:, 2],
            "split": np.where(np.arange(n) % 2, "test", "train").astype(object),
        }
    )
    store = ArtifactStore(root)
    robot = {"name": "linear_gaussian"}
    store.write_dataset("ds-lingauss0001", frame, {"robot": robot})
    spec = BNNSpec(
        n_inputs=n_in,
        hidden=(),
        n_networks=n_out,
        noise_var=tuple(noise_var),
        input_names=("u_0", "u_1"),
        output_names=("p_x", "p_y", "p_z"),
    )
    curves = TrainingCurves(*(np.zeros((1, n_out)) for _ in TrainingCurves.NAMES))
    bnn = TrainedBNN(
        spec,
        TrainConfig(),
        [w_mu],
        [w_sigma],
        [b_mu],
        [b_sigma],
        np.zeros(n_in),
        np.ones(n_in),
        np.zeros(n_out),
        np.ones(n_out),
        noise_var,
        curves,
        np.zeros(n_out),
        0,
    )
    columns = GroupColumns(["u_0", "u_1"], ["p_x", "p_y", "p_z"], [])
    write_model(
        store,
        "md-lingauss0001",
        {"kinematic": LearnedGroup(bnn, columns)},
        {"lineage": {"dataset": "ds-lingauss0001"}, "robot": robot},
    )
    return "md-lingauss0001"


@pytest.mark.slow
def test_coverage_is_nominal_on_a_well_specified_model(tmp_path):
    root = tmp_path / "store"
    model_id = _linear_gaussian_store(root)
    eval_id = ok(himpc("evaluate-model", f"model={model_id}", *FAST, f"paths.root={root}"))
    m = json.loads((root / "evaluations" / eval_id / "metrics.json").read_text())["kinematic"]
    n_test = 2000
    for k in (1, 2, 3):
        p = 2 * NormalDist().cdf(k) - 1
        tol = 4 * np.sqrt(p * (1 - p) / n_test)  # 4 binomial standard errors
        np.testing.assert_allclose(m["coverage_test"][f"{k}sigma"], p, atol=tol)
    levels = np.asarray(m["calibration_levels"])
    tol = 4 * np.sqrt(levels * (1 - levels) / n_test)[:, None]
    assert np.all(np.abs(np.asarray(m["calibration_observed"]) - levels[:, None]) <= tol)


@pytest.mark.slow  # the module's evaluated fixture (a full evaluation) runs in CI's slow list
def test_heldout_trains_on_the_other_curves_only(evaluated):
    from himpc_cli.bnn.stage_config import LaplaceSettings
    from himpc_cli.evaluation.heldout import run_heldout
    from himpc_cli.models.artifact import load_model

    store = ArtifactStore(evaluated.root)
    group = load_model(store, evaluated.model_id).groups["kinematic"]
    frame, _ = store.load_dataset(evaluated.dataset_id)
    result = run_heldout(group, frame, 0, ["x", "y", "z"], LaplaceSettings())
    m = result.metrics
    assert m["train_trajectories"] == [1, 2]
    assert m["n_test"] == int((frame["trajectory"] == 0).sum())
    assert m["n_train"] == int(((frame["trajectory"] != 0) & (frame["split"] == "train")).sum())
    assert set(m["posteriors"]) == {"meanfield", "laplace"}
    assert result.table.rows and set(result.curves) == {"meanfield", "laplace"}


# --------------------------------------------------------------------------- self-motion
def test_self_motion_scans_keep_the_true_tip_and_the_bounds():
    robot = RobotModel(RobotConfig())
    rng = np.random.default_rng(0)
    bounds = robot.position_bounds
    starts = rng.uniform(-0.3, 0.3, size=(3, robot.n_motors)) * bounds
    std = np.full(robot.n_motors, 0.5)
    cfg = SelfMotionConfig(n_postures=3, length=4.0, step=0.5, seed=3)
    scans = self_motion_scans(robot.true, starts, std, bounds, cfg)
    fk, jac = robot.true.casadi_functions
    for scan, start in zip(scans, starts, strict=True):
        assert len(scan.thetas) > 3
        np.testing.assert_allclose(scan.thetas[np.argmin(np.abs(scan.arc))], start)
        tips = robot.true.tip_positions(scan.thetas)
        assert np.max(np.linalg.norm(tips - scan.tip, axis=1)) < 1e-8
        assert np.all(np.abs(scan.thetas) <= bounds)
        assert np.all(np.diff(scan.arc) > 0) and scan.arc[-1] <= 4.0 + 1e-9
        # the posture really moves (along the null space, the tip fixed)
        assert np.linalg.norm((scan.thetas[-1] - scan.thetas[0]) / std) > 1.0
    basis = null_basis(np.asarray(jac(starts[0])))
    assert basis.shape == (robot.n_motors, robot.n_motors - 3)
    np.testing.assert_allclose(np.asarray(jac(starts[0])) @ basis, 0.0, atol=1e-12)


def test_scans_stop_at_a_motor_bound():
    robot = RobotModel(RobotConfig())
    bounds = robot.position_bounds
    start = 0.95 * bounds * np.array([1, -1, 1, -1, 1])
    cfg = SelfMotionConfig(n_postures=1, length=200.0, step=1.0, seed=0)
    (scan,) = self_motion_scans(robot.true, start[None], np.ones(5), bounds, cfg)
    assert np.all(np.abs(scan.thetas) <= bounds)
    assert scan.arc[-1] - scan.arc[0] < 400.0  # at least one direction ended early


def test_distance_and_spearman():
    data = np.array([[0.0, 0.0], [2.0, 0.0], [0.0, 4.0]])
    dist = PostureDistance(data)
    np.testing.assert_allclose(dist(data), 0.0)
    far = dist(np.array([[0.0, -dist.std[1] * 3]]))
    np.testing.assert_allclose(far, [3.0])
    assert spearman(np.arange(5.0), np.arange(5.0) ** 3) == pytest.approx(1.0)
    assert spearman(np.arange(5.0), -np.arange(5.0)) == pytest.approx(-1.0)
    assert spearman(np.ones(5), np.arange(5.0)) is None


def test_targets_hold_or_not_as_measured():
    cov = {f"{k}sigma": [c] * 3 for k, c in ((1, 0.68), (2, 0.95), (3, 0.997))}
    cov |= {f"{k}sigma_nominal": [2 * NormalDist().cdf(k) - 1] * 3 for k in (1, 2, 3)}
    indist = {
        "meanfield": {"rmse_test": [0.1, 0.1, 0.1], "coverage_test": cov},
        "laplace": {"rmse_test": [0.1, 0.2, 0.1], "coverage_test": cov},
    }
    held = {
        "posteriors": {
            "meanfield": {"coverage": {"2sigma": [0.95, 0.91, 0.9]}},
            "laplace": {"coverage": {"2sigma": [0.95, 0.89, 0.99]}},
        }
    }
    sm = {
        "posteriors": {
            "meanfield": {"spearman_sigma_error_median": 0.5, "ratio_median_off_data": 0.04},
            "laplace": {"spearman_sigma_error_median": 0.85, "ratio_median_off_data": 1.5},
        }
    }
    rows = evaluate_targets(["meanfield", "laplace"], indist, held, sm, None)

    def holds(posterior: str, prefix: str) -> bool | None:
        (row,) = [r for r in rows if r["posterior"] == posterior and r["target"].startswith(prefix)]
        return row["holds"]

    assert holds("meanfield", "held-out curve") is True
    assert holds("laplace", "held-out curve") is False
    assert holds("meanfield", "self-motion Spearman") is False
    assert holds("laplace", "self-motion Spearman") is True
    assert holds("meanfield", "self-motion σ_P/|error|") is False
    assert holds("laplace", "self-motion σ_P/|error|") is True
    assert holds("laplace", "Table I test RMSE") is False  # the y RMSE got worse
    assert holds("laplace", "Table I test |coverage") is True
    assert not any(r["target"].startswith("runs") for r in rows)


# --------------------------------------------------------------------------- bad requests
@pytest.mark.slow  # a module fixture of a full stage run: in CI's slow list
def test_missing_heldout_curve_is_a_one_line_error(private):
    before = snapshot(private.root)
    result = himpc("evaluate-model", "heldout.trajectory=7", f"paths.root={private.root}")
    assert_user_error(result, "heldout.trajectory=7", private.dataset_id, "0, 1, 2")
    assert snapshot(private.root) == before


@pytest.mark.slow  # a module fixture of a full stage run: in CI's slow list
def test_dataset_without_trajectory_is_a_one_line_error(private):
    """The held-out curve is cut from the model's training dataset, never from the
    evaluated one: a model evaluated on a dataset without trajectories still gets it, and
    a training dataset without them is a one-line error."""
    store = ArtifactStore(private.root)
    frame, manifest = store.load_dataset(private.dataset_id)
    keep = {k: v for k, v in manifest.items() if k in ("robot", "noise", "config", "lineage")}
    store.write_dataset("ds-notraj000001", frame.drop(columns=["trajectory"]), keep)
    result = himpc(
        "evaluate-model",
        "dataset=ds-notraj000001",
        "selfmotion.enabled=false",
        "gp.enabled=false",
        f"paths.root={private.root}",
    )
    assert result.exit_code == 0, result.stdout + result.stderr
    folder = store.path("evaluations", last_line(result))
    held = json.loads((folder / "metrics.json").read_text())["heldout"]
    assert held["n_test"] == int((frame["trajectory"] == 2).sum())  # the model's dataset
    with pytest.raises(UserError) as error:
        check_heldout(HeldoutConfig(trajectory=2), frame.drop(columns=["trajectory"]), "ds-x")
    message = str(error.value)
    assert "heldout.trajectory=2" in message and "'trajectory'" in message
    assert "ds-x" in message and "heldout.trajectory=null" in message


@pytest.mark.slow  # a module fixture of a full stage run: in CI's slow list
def test_missing_run_and_run_of_another_robot(private):
    before = snapshot(private.root)
    result = himpc("evaluate-model", *FAST, "runs=[run-000000000000]", f"paths.root={private.root}")
    assert_user_error(result, "runs:", "run-000000000000")
    store = ArtifactStore(private.root)
    manifest = store.verify("runs", private.run_id)
    folder = store.path("runs", private.run_id)
    files = {name: (folder / name).read_bytes() for name in manifest["files"]}
    extra = {k: v for k, v in manifest.items() if k not in ("id", "files", "created")}
    extra["robot"] = {**extra["robot"], "name": "other_arm"}
    store.write_artifact("runs", "run-otherarm0001", files, extra)
    before = snapshot(private.root)
    result = himpc(
        "evaluate-model",
        *FAST,
        f"runs=[{private.run_id},run-otherarm0001]",
        f"paths.root={private.root}",
    )
    assert_user_error(result, "run-otherarm0001", "'other_arm'", "'micro_iges'")
    assert snapshot(private.root) == before


@pytest.mark.slow  # a module fixture of a full stage run: in CI's slow list
def test_bad_option_values_name_the_field(private):
    for override, field in (
        ("selfmotion.n_postures=0", "selfmotion.n_postures"),
        ("selfmotion.step=-1", "selfmotion.step"),
        ("selfmotion.bin_edges=[0,2,1]", "selfmotion.bin_edges"),
        ("heldout.trajectory=-1", "heldout.trajectory"),
        ("targets.off_data_distance=-2", "targets.off_data_distance"),
    ):
        result = himpc("evaluate-model", override, f"paths.root={private.root}")
        assert_user_error(result, field)


@pytest.mark.slow  # the module's evaluated fixture (a full evaluation) runs in CI's slow list
def test_evaluation_id_depends_on_the_options(evaluated, private):
    def eval_id(held: int | None = 2, runs: tuple[str, ...] = (), **selfmotion) -> str:
        opts = EvaluateModelStageConfig(selfmotion=SelfMotionConfig(**selfmotion))
        return content_id(
            "evaluations", evaluation_identity("md-1", "ds-1", held, opts, list(runs))
        )

    variants = [
        eval_id(),
        eval_id(held=None),
        eval_id(held=1),
        eval_id(runs=("run-a",)),
        eval_id(runs=("run-a", "run-b")),
        eval_id(enabled=False),
        eval_id(length=5.0),
        eval_id(seed=1),
        eval_id(n_postures=3),
        eval_id(bin_edges=[0.0, 1.0]),
    ]
    assert len(set(variants)) == len(variants)
    # a disabled test's settings do not matter; the same request gives the same id
    assert eval_id(enabled=False, seed=4) == eval_id(enabled=False) and eval_id() == eval_id()
    # end to end: Table I only is another artifact than the fixture's full evaluation
    fast = ok(himpc("evaluate-model", *FAST, f"paths.root={evaluated.root}"))
    assert fast != evaluated.eval_id
    m = json.loads((evaluated.root / "evaluations" / fast / "metrics.json").read_text())
    assert m["heldout"] is None and m["selfmotion"] is None and m["closed_loop"] is None


@pytest.mark.slow  # a module fixture of a full stage run: in CI's slow list
def test_nonfinite_rows_are_counted_and_warned(private):
    store = ArtifactStore(private.root)
    frame, manifest = store.load_dataset(private.dataset_id)
    test_rows = np.flatnonzero(frame["split"].to_numpy() == "test")
    frame.loc[test_rows[:2], "p_x"] = np.nan
    frame.loc[test_rows[5], "theta_1"] = np.inf
    keep = {k: v for k, v in manifest.items() if k in ("robot", "noise", "config", "lineage")}
    store.write_dataset("ds-nanrows00001", frame, keep)
    result = himpc("evaluate-model", "dataset=ds-nanrows00001", *FAST, f"paths.root={private.root}")
    eval_id = ok(result)
    warnings = [line for line in result.stderr.splitlines() if line.startswith("warning:")]
    assert any("kinematic" in w and "dropped 3 of" in w for w in warnings), result.stderr
    assert any("dynamic" in w and "dropped 1 of" in w for w in warnings), result.stderr
    m = json.loads((private.root / "evaluations" / eval_id / "metrics.json").read_text())
    assert m["nonfinite_rows_dropped"] == {"kinematic": 3, "dynamic": 1}
    assert m["kinematic"]["nonfinite_rows_dropped"] == 3
    # another dataset than the model's own: one evaluation set of all its rows
    assert m["kinematic"]["evaluated_rows"] == "Evaluation set"
    assert all(np.isfinite(m["kinematic"]["rmse_evaluation"]))
