"""Datasets: sample tables stored as immutable artifacts of kind ``datasets``.

A dataset dir holds

* ``samples.mcap``: the time-stamped samples as an MCAP recording (JSON messages with
  JSON schemas, for the ``mcap`` reader and Foxglove; see ``mcap_io``);
* ``samples.npz``: an exact columnar copy of the same table (one array per column),
  which ``load_dataset`` reads: 11,500 rows load in milliseconds, where decoding the
  JSON messages takes most of a second;
* ``manifest.json``: sha256 of both files, ``data_sha256`` (of ``samples.mcap``), the
  columns and dtypes, row count and split sizes, plus what the stage adds (resolved
  config, seed, robot description, noise, package versions, lineage).

Column contract of a collected dataset (n motors, SI units: s, rad, rad/s, N·m, m):
``t``, ``trajectory`` (int), ``split`` ("train"/"test"), ``theta_cmd_{i}``,
``theta_{i}``, ``theta_dot_{i}``, ``tau_{i}``, ``tau_true_{i}`` for i in 0..n-1,
``p_app_x/y/z``, ``p_x/y/z``, ``p_true_x/y/z``. The storage itself is generic over columns.
"""

from __future__ import annotations

import hashlib
import io
from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import pandas as pd

from himpc_cli.errors import UserError
from himpc_cli.store.artifacts import content_id, to_plain
from himpc_cli.store.mcap_io import read_frame_mcap, restore_column, write_frame_mcap

if TYPE_CHECKING:
    from himpc_cli.store.artifacts import ArtifactStore

KIND = "datasets"
SAMPLES_MCAP = "samples.mcap"
SAMPLES_NPZ = "samples.npz"
ID_EXCLUDED_KEYS = ("paths", "hydra")
"""Top-level config keys that do not change the data, hence not the id."""


def dataset_id_for(config: Any) -> str:
    """``ds-<12 hex>`` from the canonical JSON of the resolved config minus
    ``ID_EXCLUDED_KEYS`` (accepts a dict, DictConfig or dataclass)."""
    plain = to_plain(config)
    if not isinstance(plain, dict):
        raise TypeError("dataset_id_for needs a mapping config")
    return content_id(KIND, {k: v for k, v in plain.items() if k not in ID_EXCLUDED_KEYS})


def frame_dtypes(frame: pd.DataFrame) -> list[str]:
    """``str(dtype)`` of every column, in order."""
    return [str(frame[c].dtype) for c in frame.columns]


def npz_bytes(frame: pd.DataFrame) -> bytes:
    """The frame as an uncompressed ``.npz``: arrays ``c0, c1, ...`` (string columns as
    unicode arrays) plus ``__columns__`` and ``__dtypes__``."""
    arrays: dict[str, np.ndarray] = {
        "__columns__": np.asarray([str(c) for c in frame.columns], dtype=str),
        "__dtypes__": np.asarray(frame_dtypes(frame), dtype=str),
    }
    for k, col in enumerate(frame.columns):
        series = frame[col]
        if series.dtype.kind in ("f", "i", "u", "b"):
            arrays[f"c{k}"] = series.to_numpy()
        else:
            values = series.tolist()
            if not all(isinstance(v, str) for v in values):
                raise ValueError(f"column '{col}': only numeric, bool and str columns")
            arrays[f"c{k}"] = np.asarray(values, dtype=str)
    buf = io.BytesIO()
    np.savez(buf, **arrays)
    return buf.getvalue()


def read_npz_frame(path: Path | bytes) -> pd.DataFrame:
    """Inverse of ``npz_bytes`` (exact columns, dtypes and values), from a file or its
    bytes."""
    source = io.BytesIO(path) if isinstance(path, bytes) else path
    with np.load(source, allow_pickle=False) as data:
        columns = data["__columns__"].tolist()
        dtypes = data["__dtypes__"].tolist()
        cols = {}
        for k, (name, dtype) in enumerate(zip(columns, dtypes, strict=True)):
            arr = data[f"c{k}"]
            cols[name] = arr if arr.dtype.kind != "U" else restore_column(arr.tolist(), dtype)
    return pd.DataFrame(cols, columns=columns)


def _summary(frame: pd.DataFrame) -> dict[str, Any]:
    out: dict[str, Any] = {
        "n_samples": len(frame),
        "columns": [str(c) for c in frame.columns],
        "dtypes": frame_dtypes(frame),
    }
    if "split" in frame.columns:
        counts = frame["split"].value_counts()
        out["split"] = {str(k): int(v) for k, v in counts.sort_index(ascending=False).items()}
    if "t" in frame.columns and len(frame):
        out["duration_s"] = float(frame["t"].iloc[-1] - frame["t"].iloc[0])
    return out


def write_dataset(
    store: ArtifactStore, dataset_id: str, frame: pd.DataFrame, manifest_extra: Mapping[str, Any]
) -> Path:
    """Store ``frame`` as dataset ``dataset_id``; an existing id is verified and reused.

    The manifest holds ``manifest_extra`` (its keys win over the computed summary
    ``n_samples``/``split``) plus ``columns``, ``dtypes``, ``data_sha256`` and ``files``.
    """
    if store.exists(KIND, dataset_id):
        store.verify(KIND, dataset_id)
        return store.path(KIND, dataset_id)
    frame = frame.reset_index(drop=True)
    buf = io.BytesIO()
    write_frame_mcap(frame, buf, {"dataset_id": dataset_id})
    mcap = buf.getvalue()
    manifest = {**_summary(frame), **dict(manifest_extra)}
    manifest.setdefault("lineage", {"source": manifest.get("source", "unknown")})
    manifest.update({"data_file": SAMPLES_MCAP, "data_sha256": hashlib.sha256(mcap).hexdigest()})
    return store.write_artifact(
        KIND, dataset_id, {SAMPLES_MCAP: mcap, SAMPLES_NPZ: npz_bytes(frame)}, manifest
    )


def combine_frames(frames: Mapping[str, pd.DataFrame]) -> pd.DataFrame:
    """The rows of the datasets' frames (id -> frame) one after the other, in order, with
    a fresh index; UserError naming a dataset whose columns (names and order) differ from
    the first one's."""
    items = list(frames.items())
    first_id, first = items[0]
    for dataset_id, frame in items[1:]:
        if list(frame.columns) != list(first.columns):
            raise UserError(
                f"dataset {dataset_id}: its columns differ from those of dataset {first_id}"
            )
    return pd.concat([f for _, f in items], ignore_index=True)


def load_dataset(
    store: ArtifactStore, ref: str, source: str = "npz"
) -> tuple[pd.DataFrame, dict[str, Any]]:
    """Samples and manifest of dataset ``ref`` (id, unique prefix or ``latest``), after
    verifying every file's sha256 (and the folder: ``ArtifactStore.verify``); the samples
    are read through ``ArtifactStore.read_file``. ``source="mcap"`` decodes the MCAP
    recording instead of the columnar copy (same result, slower). Nothing is modified."""
    dataset_id = store.resolve(KIND, ref)
    manifest = store.verify(KIND, dataset_id)
    folder = store.path(KIND, dataset_id)
    name = SAMPLES_NPZ if source == "npz" and SAMPLES_NPZ in manifest["files"] else SAMPLES_MCAP
    path = folder / name
    data = store.read_file(KIND, dataset_id, name, manifest)
    try:
        frame = read_npz_frame(data) if name == SAMPLES_NPZ else read_frame_mcap(data)
    except Exception as exc:  # noqa: BLE001 - any unreadable stored file is bad input
        raise UserError(f"{path}: unreadable samples: {exc}") from None
    if manifest.get("columns") not in (None, [str(c) for c in frame.columns]):
        raise UserError(f"{path}: columns do not match the manifest")
    return frame, manifest


def summarize(manifest: Mapping[str, Any]) -> dict[str, str]:
    """One table row for ``himpc datasets``: id, created, n_samples, robot, source and a
    short config summary (robust to missing keys and to unreadable manifests)."""
    if "error" in manifest:
        return {
            "id": str(manifest.get("id")),
            "created": "",
            "n_samples": "",
            "robot": "",
            "source": "",
            "config": f"[red]{manifest['error']}[/]",
        }
    config = manifest.get("config") or {}
    robot = manifest.get("robot") or {}
    collection = config.get("collection") or {}
    noise = manifest.get("noise") or config.get("noise") or {}
    parts = []
    if "radii" in collection:
        parts.append("r=" + "/".join(f"{1e3 * r:g}" for r in collection["radii"]) + " mm")
    if "sample_period" in collection:
        parts.append(f"dt={collection['sample_period']:g} s")
    if "tip_position_std" in noise:
        parts.append(f"σp={1e3 * noise['tip_position_std']:g} mm")
    if "motor_torque_std" in noise:
        parts.append(f"στ={noise['motor_torque_std']:g} N·m")
    seed = manifest.get("seed", config.get("seed"))
    if seed is not None:
        parts.append(f"seed={seed}")
    return {
        "id": str(manifest.get("id")),
        "created": str(manifest.get("created", ""))[:19].replace("T", " "),
        "n_samples": str(manifest.get("n_samples", "")),
        "robot": str(robot.get("name") or (config.get("robot") or {}).get("name", "")),
        "source": str(manifest.get("source") or collection.get("source", "")),
        "config": ", ".join(parts),
    }
