"""The ``import-data`` stage: a user's logged samples (CSV or Parquet) into the store.

The file's named columns are mapped onto the dataset column contract (``theta_{i}``,
``theta_dot_{i}``, ``tau_{i}``, ``p_*``, ``p_app_*``, ``t``), converted to SI units and split
point-wise into train/test, so that ``train-bnn`` and ``evaluate-model`` run on it unchanged:
the network input and output sizes come from the columns, and without approximate-model
columns the kinematic networks learn the tip position itself.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from omegaconf import DictConfig, OmegaConf

from himpc_cli.collection.split import assign_split
from himpc_cli.errors import UserError
from himpc_cli.store import ArtifactStore
from himpc_cli.store.artifacts import sha256_file

AXES = ("x", "y", "z")


def read_table(path: Path) -> pd.DataFrame:
    """The file as a DataFrame; UserError naming it if it is missing or unreadable."""
    if not path.is_file():
        raise UserError(f"file: no such file {path}")
    suffix = path.suffix.lower()
    try:
        if suffix == ".csv":
            return pd.read_csv(path)
        if suffix in (".parquet", ".pq"):
            return pd.read_parquet(path)
    except (OSError, ValueError, pd.errors.ParserError) as exc:
        raise UserError(f"{path}: unreadable {suffix[1:]} file: {exc}") from None
    raise UserError(f"file: {path} is neither .csv nor .parquet")


def _take(table: pd.DataFrame, names: list[str], field: str, path: Path) -> np.ndarray:
    missing = [n for n in names if n not in table.columns]
    if missing:
        raise UserError(f"columns.{field}: {path.name} has no column(s) {', '.join(missing)} "
                        f"(it has: {', '.join(map(str, table.columns))})")
    try:
        values = table[names].to_numpy(dtype=float)
    except ValueError as exc:
        raise UserError(f"columns.{field}: non-numeric values in {path.name}: {exc}") from None
    bad = ~np.isfinite(values)
    if bad.any():
        col = names[int(np.argmax(bad.any(axis=0)))]
        rows = np.flatnonzero(~np.isfinite(table[col].to_numpy(dtype=float)))[:5]
        raise UserError(f"columns.{field}: column '{col}' of {path.name} has NaN/inf values "
                        f"(first rows {rows.tolist()})")
    return values


def build_frame(table: pd.DataFrame, cfg: Any, path: Path) -> pd.DataFrame:
    """The dataset frame in the project's column contract, SI units."""
    cols, units = cfg.columns, cfg.units
    if not cols.motors:
        raise UserError("columns.motors: name the motor (or tendon) position columns")
    if len(cols.tip) != 3:
        raise UserError(f"columns.tip: needs the 3 tip position columns x, y, z, got "
                        f"{list(cols.tip)}")
    n = len(cols.motors)
    for field in ("motor_velocities", "torques"):
        given = list(getattr(cols, field))
        if given and len(given) != n:
            raise UserError(f"columns.{field}: {len(given)} columns for {n} motors")
    if cols.approx_tip and len(cols.approx_tip) != 3:
        raise UserError("columns.approx_tip: needs 3 columns x, y, z or none")
    data: dict[str, np.ndarray] = {}
    if cols.time:
        data["t"] = _take(table, [cols.time], "time", path)[:, 0] * units.time
    else:
        data["t"] = np.arange(len(table), dtype=float) * units.time
    for i, value in enumerate(_take(table, list(cols.motors), "motors", path).T):
        data[f"theta_{i}"] = value * units.motors
    if cols.motor_velocities:
        velocities = _take(table, list(cols.motor_velocities), "motor_velocities", path)
        for i, value in enumerate(velocities.T):
            data[f"theta_dot_{i}"] = value * units.motor_velocities
    if cols.torques:
        for i, value in enumerate(_take(table, list(cols.torques), "torques", path).T):
            data[f"tau_{i}"] = value * units.torques
    for a, value in zip(AXES, _take(table, list(cols.tip), "tip", path).T, strict=True):
        data[f"p_{a}"] = value * units.tip
    if cols.approx_tip:
        approx = _take(table, list(cols.approx_tip), "approx_tip", path)
        for a, value in zip(AXES, approx.T, strict=True):
            data[f"p_app_{a}"] = value * units.tip
    return pd.DataFrame(data)


def run_import_data(cfg: DictConfig, store: ArtifactStore | None = None) -> str:
    """Import ``cfg.file`` as a dataset; returns its id."""
    store = store or ArtifactStore(cfg.paths.root)
    path = Path(str(cfg.file)).expanduser().resolve()
    table = read_table(path)
    frame = build_frame(table, cfg, path)
    frame.insert(1, "split", assign_split(len(frame), float(cfg.test_fraction), int(cfg.seed),
                                          "test_fraction"))
    config = OmegaConf.to_container(cfg, resolve=True)
    file_sha = sha256_file(path)
    identity = {k: v for k, v in config.items() if k not in ("paths", "file")}
    dataset_id = store.dataset_id_for({**identity, "file_sha256": file_sha})
    if store.exists("datasets", dataset_id):
        store.verify("datasets", dataset_id)
        print(f"dataset {dataset_id} already holds this file and config; reusing it")
        print(dataset_id)
        return dataset_id
    store.require_writable("datasets", dataset_id)
    n_motors = len(cfg.columns.motors)
    names = list(cfg.motor_names) or [str(c) for c in cfg.columns.motors]
    if len(names) != n_motors:
        raise UserError(f"motor_names: {len(names)} names for {n_motors} motors")
    manifest = {
        "source": "file",
        "lineage": {"source": "file", "file": str(path), "file_sha256": file_sha},
        "seed": int(cfg.seed),
        "robot": {"name": str(cfg.robot_name), "motor_names": names, "n_motors": n_motors},
        "noise": OmegaConf.to_container(cfg.noise, resolve=True),
        "config": config,
    }
    store.write_dataset(dataset_id, frame, manifest)
    print(f"imported {len(frame)} samples of {n_motors} motors from {path.name}")
    print(dataset_id)
    return dataset_id
