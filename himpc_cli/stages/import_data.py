"""The ``import-data`` stage: a user's logged samples (CSV or Parquet) into the store.

The file's named columns are mapped onto the dataset column contract (``theta_{i}``,
``theta_dot_{i}``, ``tau_{i}``, ``p_*``, ``p_app_*``, ``t``, ``trajectory``) and kept under
their own names as well (both in SI units; the manifest's ``column_aliases`` records
which is which), so that ``train-bnn`` and ``evaluate-model`` run on it unchanged and
``bnn.*.inputs``/``targets`` regexes may use the file's names. The split is ``none``,
``random``, ``by_trajectory`` (whole motion patterns) or ``by_column``
(``collection/user_split.py``). Without approximate-model columns the kinematic networks
learn the tip position itself.
"""

from __future__ import annotations

import csv
from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from omegaconf import DictConfig, OmegaConf

from himpc_cli.collection.import_columns import LIST_FIELDS, resolve_mapping
from himpc_cli.collection.import_noise import import_line, tip_noise, torque_noise
from himpc_cli.collection.user_split import pattern_codes, user_split
from himpc_cli.config.import_data import ImportColumns
from himpc_cli.errors import UserError
from himpc_cli.store import ArtifactStore
from himpc_cli.store.artifacts import sha256_file

AXES = ("x", "y", "z")
CONTRACT_OWN = ("t", "split", "trajectory")
"""Contract columns that are not per-actuator or per-axis."""


def _csv_header(path: Path) -> list[str]:
    with path.open(newline="", encoding="utf-8-sig") as handle:
        return next(csv.reader(handle), [])


def check_header(names: list[str], path: Path) -> None:
    """UserError naming duplicate column headers (pandas would rename them ``a.1``)."""
    counts = Counter(n.strip() for n in names)
    dups = [n for n, c in counts.items() if c > 1]
    if dups:
        where = {n: [i + 1 for i, m in enumerate(names) if m.strip() == n] for n in dups}
        text = "; ".join(f"'{n}' (columns {', '.join(map(str, where[n]))})" for n in dups)
        raise UserError(
            f"file: {path.name} has duplicate column header(s) {text}; make each header unique"
        )


def read_table(path: Path) -> pd.DataFrame:
    """The file as a DataFrame; UserError naming it if it is missing, a directory,
    unreadable or has duplicate headers."""
    if path.is_dir():
        raise UserError(f"file: {path} is a directory; give the CSV or Parquet file in it")
    if not path.is_file():
        raise UserError(f"file: no such file {path}")
    suffix = path.suffix.lower()
    try:
        if suffix == ".csv":
            check_header(_csv_header(path), path)
            return pd.read_csv(path)
        if suffix in (".parquet", ".pq"):
            table = pd.read_parquet(path)
            check_header([str(c) for c in table.columns], path)
            return table
    except (OSError, ValueError, UnicodeDecodeError, pd.errors.ParserError) as exc:
        raise UserError(f"{path}: unreadable {suffix[1:]} file: {exc}") from None
    raise UserError(f"file: {path} is neither .csv nor .parquet")


def _take(table: pd.DataFrame, names: list[str], field: str, path: Path) -> np.ndarray:
    missing = [n for n in names if n not in table.columns]
    if missing:
        raise UserError(
            f"columns.{field}: {path.name} has no column(s) {', '.join(missing)} "
            f"(it has: {', '.join(map(str, table.columns))})"
        )
    try:
        values = table[names].to_numpy(dtype=float)
    except ValueError as exc:
        raise UserError(f"columns.{field}: non-numeric values in {path.name}: {exc}") from None
    bad = ~np.isfinite(values)
    if bad.any():
        col = names[int(np.argmax(bad.any(axis=0)))]
        rows = np.flatnonzero(~np.isfinite(table[col].to_numpy(dtype=float)))[:5]
        raise UserError(
            f"columns.{field}: column '{col}' of {path.name} has NaN/inf values "
            f"(first rows {rows.tolist()})"
        )
    return values


def motor_factor(units: Any) -> float:
    """Factor of the motor columns to SI: rad for angles, m for lengths."""
    return float(units.angle_to_rad if units.motor == "angle" else units.length_to_m)


def _check_shapes(cols: Any) -> int:
    if not cols.motors:
        raise UserError("columns.motors: name the motor (or tendon) position columns")
    if len(cols.tip) != 3:
        raise UserError(
            f"columns.tip: needs the 3 tip position columns x, y, z, got {list(cols.tip)}"
        )
    n = len(cols.motors)
    for field in ("motor_velocities", "torques"):
        given = list(getattr(cols, field))
        if given and len(given) != n:
            raise UserError(f"columns.{field}: {len(given)} columns for {n} motors")
    if cols.approx_tip and len(cols.approx_tip) != 3:
        raise UserError("columns.approx_tip: needs 3 columns x, y, z or none")
    return n


def build_frame(
    table: pd.DataFrame, cols: ImportColumns, units: Any, path: Path
) -> tuple[pd.DataFrame, dict[str, str], dict[int, str] | None]:
    """The dataset frame in SI units: the contract columns, then the mapped columns under
    the file's names; the aliases (file name → contract name) and the pattern codes.
    ``cols``: the column mapping resolved against the file (``resolve_mapping``)."""
    n = _check_shapes(cols)
    motor = motor_factor(units)
    data: dict[str, np.ndarray] = {}
    aliases: dict[str, str] = {}

    def put(names: list[str], field: str, contract: list[str], factor: float) -> None:
        for name, key, value in zip(
            names, contract, _take(table, names, field, path).T, strict=True
        ):
            data[key] = value * factor
            aliases[str(name)] = key

    if cols.time:
        put([cols.time], "time", ["t"], units.time_to_s)
    else:
        data["t"] = np.arange(len(table), dtype=float) * units.time_to_s
    put(list(cols.motors), "motors", [f"theta_{i}" for i in range(n)], motor)
    if cols.motor_velocities:
        put(
            list(cols.motor_velocities),
            "motor_velocities",
            [f"theta_dot_{i}" for i in range(n)],
            motor / units.time_to_s,
        )
    if cols.torques:
        put(list(cols.torques), "torques", [f"tau_{i}" for i in range(n)], units.torque_to_nm)
    put(list(cols.tip), "tip", [f"p_{a}" for a in AXES], units.length_to_m)
    if cols.approx_tip:
        put(list(cols.approx_tip), "approx_tip", [f"p_app_{a}" for a in AXES], units.length_to_m)
    codes = None
    if cols.pattern:
        if cols.pattern not in table.columns:
            raise UserError(
                f"columns.pattern: {path.name} has no column {cols.pattern} "
                f"(it has: {', '.join(map(str, table.columns))})"
            )
        data["trajectory"], codes = pattern_codes(table[cols.pattern])
    frame = pd.DataFrame(data)
    own = {name: key for name, key in aliases.items() if name != key}
    for name, key in own.items():
        if name in frame.columns or name in CONTRACT_OWN:
            raise UserError(
                f"columns: file column '{name}' (mapped to {key}) has the name of "
                f"another dataset column; rename it in the file"
            )
        frame[name] = frame[key]
    if cols.pattern and cols.pattern not in frame.columns:
        frame[str(cols.pattern)] = table[cols.pattern].astype(str).to_numpy()
    return frame, own, codes


def noise_record(
    noise: Any, frame: pd.DataFrame, labels: np.ndarray | None, n_motors: int
) -> tuple[dict[str, Any], dict[str, Any]]:
    """The manifest's ``noise`` (stds in SI, None: to be learned) and ``noise_sources``
    (how each was obtained); repeats are searched in the train split (all rows without
    a split)."""
    rows = np.ones(len(frame), dtype=bool) if labels is None else labels == "train"
    postures = frame[[f"theta_{i}" for i in range(n_motors)]].to_numpy()[rows]
    tips = frame[[f"p_{a}" for a in AXES]].to_numpy()[rows]
    where = "file" if labels is None else "train split"
    tip, tip_source = tip_noise(noise, postures, tips, where)
    torque, torque_source = torque_noise(noise, "tau_0" in frame.columns)
    values = {"tip_position_std": tip, "motor_torque_std": torque}
    sources = {"tip_position_std": tip_source}
    if torque_source is not None:
        sources["motor_torque_std"] = torque_source
    return values, sources


def run_import_data(cfg: DictConfig, store: ArtifactStore | None = None) -> str:
    """Import ``cfg.file`` as a dataset; returns its id."""
    store = store or ArtifactStore(cfg.paths.root)
    path = Path(str(cfg.file)).expanduser().resolve()
    table = read_table(path)
    columns = resolve_mapping(cfg.columns, [str(c) for c in table.columns], path)
    frame, aliases, codes = build_frame(table, columns, cfg.units, path)
    labels = user_split(table, cfg)
    n_motors = len(columns.motors)
    noise, noise_sources = noise_record(cfg.noise, frame, labels, n_motors)
    if labels is not None:
        frame.insert(1, "split", labels)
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
    names = list(cfg.motor_names) or list(columns.motors)
    if len(names) != n_motors:
        raise UserError(f"motor_names: {len(names)} names for {n_motors} motors")
    manifest = {
        "source": "file",
        "lineage": {"source": "file", "file": str(path), "file_sha256": file_sha},
        "seed": int(cfg.seed),
        "robot": {"name": str(cfg.robot_name), "motor_names": names, "n_motors": n_motors},
        "noise": noise,
        "noise_sources": noise_sources,
        "columns_resolved": {f: getattr(columns, f) for f in LIST_FIELDS},
        "column_aliases": aliases,
        "trajectories": ({str(k): v for k, v in codes.items()} if codes is not None else None),
        "split_mode": str(cfg.split),
        "config": config,
    }
    store.write_dataset(dataset_id, frame, manifest)
    sizes = (
        "no split"
        if labels is None
        else f"{int((labels == 'train').sum())} train / {int((labels == 'test').sum())} test"
    )
    print(f"imported {len(frame)} samples of {n_motors} motors from {path.name} ({sizes})")
    print(import_line(noise["tip_position_std"], noise_sources["tip_position_std"]))
    print(dataset_id)
    return dataset_id
