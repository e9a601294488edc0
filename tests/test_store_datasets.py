"""Datasets: MCAP round trip, columnar copy, ids, loading, CLI listing."""

from __future__ import annotations

import json
import time

import numpy as np
import pandas as pd
import pytest
from conftest import make_frame
from mcap.reader import make_reader
from omegaconf import OmegaConf

from himpc_cli.errors import UserError
from himpc_cli.store.datasets import SAMPLES_MCAP, SAMPLES_NPZ, dataset_id_for
from himpc_cli.store.mcap_io import layout_for, read_frame_mcap, write_frame_mcap


def test_mcap_round_trip_exact(tmp_path, frame):
    path = tmp_path / "s.mcap"
    write_frame_mcap(frame, path)
    back = read_frame_mcap(path)
    pd.testing.assert_frame_equal(back, frame, check_exact=True)
    assert list(back.dtypes) == list(frame.dtypes)
    assert list(back.columns) == list(frame.columns)


def test_mcap_readable_by_mcap_reader(tmp_path, frame):
    path = tmp_path / "s.mcap"
    write_frame_mcap(frame, path)
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        topics = {c.topic: c for c in summary.channels.values()}
        assert set(topics) == {"/motors", "/tip", "/sample"}
        for channel in topics.values():
            schema = summary.schemas[channel.schema_id]
            assert channel.message_encoding == "json" and schema.encoding == "jsonschema"
            assert json.loads(schema.data)["type"] == "object"
        messages = list(reader.iter_messages(topics=["/motors", "/tip"]))
    assert len(messages) == 2 * len(frame)
    _, _, first = messages[0]
    assert first.log_time == 0
    motors = [json.loads(m.data) for _, c, m in messages if c.topic == "/motors"]
    tip = [json.loads(m.data) for _, c, m in messages if c.topic == "/tip"]
    assert motors[10]["theta_cmd"] == frame.loc[10, [f"theta_cmd_{i}" for i in range(5)]].tolist()
    assert tip[10]["p_true"] == {a: frame.loc[10, f"p_true_{a}"] for a in "xyz"}
    log_times = [m.log_time for _, c, m in messages if c.topic == "/tip"]
    assert log_times[10] == round(frame.loc[10, "t"] * 1e9)


def test_mcap_generic_columns(tmp_path):
    n = 50
    frame = pd.DataFrame(
        {
            "t": np.linspace(0.0, 1.0, n),
            "q_0": np.arange(n, dtype=np.float32) / 3,
            "q_1": np.ones(n),
            "p_x": np.zeros(n),
            "p_y": np.ones(n),
            "p_z": np.full(n, 0.5),
            "flag": np.arange(n) % 2 == 0,
            "count": np.arange(n, dtype=np.int32),
            "label": pd.array([f"s{i}" for i in range(n)], dtype="str"),
        }
    )
    path = tmp_path / "g.mcap"
    write_frame_mcap(frame, path)
    pd.testing.assert_frame_equal(read_frame_mcap(path), frame, check_exact=True)
    layout = layout_for(frame.columns)
    assert layout.vectors == {"q": ["q_0", "q_1"]} and list(layout.points) == ["p"]
    assert layout.scalars == ["t", "flag", "count", "label"]


def test_layout_without_full_groups():
    layout = layout_for(["t", "a_1", "b_x", "b_y", "c_0"])
    assert layout.vectors == {"c": ["c_0"]} and layout.points == {}
    assert layout.scalars == ["t", "a_1", "b_x", "b_y"]


def test_dataset_id_from_config_without_paths():
    cfg = {"seed": 0, "collection": {"n_samples": 10}, "paths": {"root": "/a"}}
    same = {"collection": {"n_samples": 10}, "seed": 0, "paths": {"root": "/b"}}
    assert dataset_id_for(cfg) == dataset_id_for(same)
    assert dataset_id_for(cfg) == dataset_id_for(OmegaConf.create(same))
    assert dataset_id_for(cfg) != dataset_id_for({**cfg, "seed": 1})


def test_write_and_load_dataset(store, frame):
    ds = dataset_id_for({"seed": 0})
    path = store.write_dataset(
        ds,
        frame,
        {"source": "synthetic", "seed": 0, "robot": {"name": "micro_iges", "n_motors": 5}},
    )
    loaded, manifest = store.load_dataset(ds)
    pd.testing.assert_frame_equal(loaded, frame, check_exact=True)
    via_mcap, _ = __import__("himpc_cli.store.datasets", fromlist=["x"]).load_dataset(
        store, ds, source="mcap"
    )
    pd.testing.assert_frame_equal(via_mcap, frame, check_exact=True)
    assert manifest["n_samples"] == len(frame)
    assert manifest["split"] == {"train": 210, "test": 90}
    assert manifest["columns"] == list(frame.columns)
    assert manifest["data_sha256"] == manifest["files"][SAMPLES_MCAP]["sha256"]
    assert set(manifest["files"]) == {SAMPLES_MCAP, SAMPLES_NPZ}
    assert (path / "manifest.json").is_file()
    assert store.load_dataset("latest")[1]["id"] == ds


def test_same_content_same_bytes(tmp_path, frame):
    from himpc_cli.store import ArtifactStore

    a, b = ArtifactStore(tmp_path / "a"), ArtifactStore(tmp_path / "b")
    pa = a.write_dataset("ds-1", frame, {})
    pb = b.write_dataset("ds-1", frame.copy(), {})
    assert (pa / SAMPLES_MCAP).read_bytes() == (pb / SAMPLES_MCAP).read_bytes()


def test_corrupt_samples_named_on_load(store, frame):
    path = store.write_dataset("ds-2", frame, {})
    target = path / SAMPLES_NPZ
    target.chmod(0o644)
    data = bytearray(target.read_bytes())
    data[len(data) // 2] ^= 0xFF
    target.write_bytes(bytes(data))
    with pytest.raises(UserError, match=str(target)):
        store.load_dataset("ds-2")


def test_load_speed_11500_rows(store):
    big = make_frame(11_500)
    store.write_dataset("ds-big", big, {})
    start = time.perf_counter()
    loaded, _ = store.load_dataset("ds-big")
    elapsed = time.perf_counter() - start
    print(f"\nload_dataset of 11,500 rows: {elapsed * 1e3:.1f} ms (checksums included)")
    assert len(loaded) == 11_500


def test_cli_datasets_and_show(runner, store, frame):
    from himpc_cli.cli import app

    empty = runner.invoke(app, ["datasets", "--root", str(store.root)])
    assert empty.exit_code == 0 and "no datasets" in empty.stdout
    store.write_dataset(
        "ds-abc123abc123",
        frame,
        {
            "source": "simulation",
            "seed": 4,
            "robot": {"name": "micro_iges", "n_motors": 5, "motor_names": ["a"] * 5},
            "noise": {"tip_position_std": 1e-4, "motor_torque_std": 0.03},
            "config": {"collection": {"radii": [0.013, 0.015]}, "seed": 4},
        },
    )
    listed = runner.invoke(app, ["datasets", "--root", str(store.root)], env={"COLUMNS": "200"})
    assert listed.exit_code == 0, listed.output
    assert "ds-abc123abc123" in listed.stdout and "micro_iges" in listed.stdout
    assert "r=13/15 mm" in listed.stdout
    shown = runner.invoke(
        app, ["show", "latest", "--root", str(store.root)], env={"COLUMNS": "200"}
    )
    assert shown.exit_code == 0, shown.output
    assert "theta_cmd_{0..4}" in shown.stdout and "train 210, test 90" in shown.stdout
    as_json = runner.invoke(app, ["show", "ds-abc", "--json", "--root", str(store.root)])
    assert json.loads(as_json.stdout)["id"] == "ds-abc123abc123"
    missing = runner.invoke(app, ["show", "ds-zzz", "--root", str(store.root)])
    assert missing.exit_code == 2
    assert missing.stderr.startswith("error: no dataset 'ds-zzz' in ")
