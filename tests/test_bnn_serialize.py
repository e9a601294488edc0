"""Artifact state: round trip through numpy.savez + JSON, and clear errors on corruption."""

from __future__ import annotations

import json

import numpy as np
import pytest

from himpc_cli.bnn import BNNSpec, TrainConfig, TrainedBNN, train_bnn_group
from himpc_cli.bnn.synthetic import smooth_regression


@pytest.fixture(scope="module")
def trained() -> TrainedBNN:
    rng = np.random.default_rng(0)
    x, _, y = smooth_regression(400, 4, 3, 0.05, rng)
    spec = BNNSpec(4, (6, 5), 3, noise_var=(1e-3, 2e-3, 3e-3), output_names=("x", "y", "z"))
    cfg = TrainConfig(max_epochs=6, batch_size=64, progress=False, eval_every=2)
    return train_bnn_group(x, y, spec, cfg, seed=2)


def _save_load(tb: TrainedBNN, tmp_path) -> tuple[dict[str, np.ndarray], dict]:
    arrays, meta = tb.to_state()
    np.savez(tmp_path / "w.npz", **arrays)
    (tmp_path / "meta.json").write_text(json.dumps(meta))
    with np.load(tmp_path / "w.npz", allow_pickle=False) as z:
        loaded = {k: z[k] for k in z.files}
    return loaded, json.loads((tmp_path / "meta.json").read_text())


def test_round_trip(trained, tmp_path) -> None:
    arrays, _ = trained.to_state()
    assert all(a.dtype == np.float64 for a in arrays.values())
    assert "layer1.w_sigma" in arrays and "layer2.b_mu" in arrays
    loaded, meta2 = _save_load(trained, tmp_path)
    tb2 = TrainedBNN.from_state(loaded, meta2)
    x = np.random.default_rng(1).normal(size=(20, 4))
    p1, p2 = trained.predict(x), tb2.predict(x)
    np.testing.assert_array_equal(p1.mean, p2.mean)
    np.testing.assert_array_equal(p1.var, p2.var)
    assert tb2.spec == trained.spec and tb2.train_cfg == trained.train_cfg
    np.testing.assert_array_equal(tb2.curves.val_rmse, trained.curves.val_rmse)  # has NaNs
    np.testing.assert_array_equal(tb2.best_epoch, trained.best_epoch)
    assert meta2["info"]["epochs_run"] == trained.info["epochs_run"]


def _corrupt(trained, edit) -> str:
    arrays, meta = trained.to_state()
    meta = json.loads(json.dumps(meta))
    edit(arrays, meta)
    with pytest.raises(ValueError) as exc:
        TrainedBNN.from_state(arrays, meta)
    msg = str(exc.value)
    assert "\n" not in msg
    return msg


def test_missing_array(trained) -> None:
    msg = _corrupt(trained, lambda a, m: a.pop("layer1.w_sigma"))
    assert msg == "BNN artifact: missing array 'layer1.w_sigma'"


def test_wrong_shape(trained) -> None:
    def edit(a, m):
        a["layer0.w_mu"] = a["layer0.w_mu"][:, :3]

    msg = _corrupt(trained, edit)
    assert msg == "BNN artifact: array 'layer0.w_mu' has shape (3, 3, 6), expected (3, 4, 6)"


def test_nan_weight(trained) -> None:
    def edit(a, m):
        a["layer2.b_mu"][1, 0] = np.nan

    assert "array 'layer2.b_mu' contains NaN or inf" in _corrupt(trained, edit)


def test_non_positive_sigma(trained) -> None:
    def edit(a, m):
        a["layer0.b_sigma"][0, 0] = 0.0

    assert "array 'layer0.b_sigma' must be strictly positive" in _corrupt(trained, edit)


def test_unexpected_array(trained) -> None:
    msg = _corrupt(trained, lambda a, m: a.__setitem__("layer3.w_mu", np.zeros(2)))
    assert msg == "BNN artifact: unexpected array 'layer3.w_mu'"


def test_bad_metadata(trained) -> None:
    assert "missing key 'spec'" in _corrupt(trained, lambda a, m: m.pop("spec"))
    assert "format_version" in _corrupt(trained, lambda a, m: m.__setitem__("format_version", 9))

    def arch(a, m):
        m["spec"]["hidden"] = [6, 4]

    assert "array 'layer1.w_mu' has shape (3, 6, 5), expected (3, 6, 4)" in _corrupt(trained, arch)

    def unknown(a, m):
        m["spec"]["depth"] = 3

    assert "unknown field(s) ['depth']" in _corrupt(trained, unknown)


def test_non_numeric_array(trained) -> None:
    def edit(a, m):
        a["norm.x_mean"] = np.array(["a", "b", "c", "d"])

    assert "array 'norm.x_mean' is not numeric" in _corrupt(trained, edit)
