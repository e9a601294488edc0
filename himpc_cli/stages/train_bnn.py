"""The ``train-bnn`` stage: fit the kinematic error and dynamic BNNs to a dataset.

Trains on the dataset's train split (its validation part for early stopping is carved out
of it); the test split is left for ``evaluate-model``. β⁻¹ is the injected noise variance
recorded in the dataset manifest unless the config fixes or learns it (paper IV-A-1).
After VI training every network also gets its linearised Laplace / GGN posterior at the VI
mean (``bnn/laplace.py``, fitted on the same rows), so the artifact holds both posteriors;
``bnn.posterior`` records which one the model uses by default.
"""

from __future__ import annotations

import dataclasses
import time
from typing import Any

import pandas as pd
from omegaconf import DictConfig, OmegaConf

from himpc_cli.bnn import BNNSpec, TrainConfig, fit_laplace, make_progress, train_bnn_group
from himpc_cli.bnn.stage_config import BNNConfig, NetworkGroupConfig
from himpc_cli.errors import UserError
from himpc_cli.models.artifact import KIND, LearnedGroup, write_model
from himpc_cli.models.columns import finite_rows, group_arrays, resolve_columns
from himpc_cli.store import ArtifactStore, content_id


def _noise_std(name: str, group: NetworkGroupConfig, manifest: dict[str, Any]) -> float:
    if group.noise_std is not None:
        return float(group.noise_std)
    value = manifest.get("noise", {}).get(group.noise_key)
    if value is None or not float(value) > 0.0:
        raise UserError(f"bnn.{name}.noise_std: the dataset records no positive noise "
                        f"'{group.noise_key}'; set bnn.{name}.noise_std or learn_noise=true")
    return float(value)


def _laplace_line(name: str, info: dict[str, Any]) -> str:
    """One console line: α, γ / P and rank per network of a group."""
    parts = [f"α {a:.3g} γ {g:.1f}/{info['n_params']} r {r}"
             for a, g, r in zip(info["alpha"], info["gamma"], info["rank"], strict=True)]
    return f"{name} Laplace: " + "; ".join(parts)


def train_split(frame: pd.DataFrame) -> pd.DataFrame:
    """Rows of the train split (all rows if the data has no ``split`` column)."""
    if "split" not in frame.columns:
        return frame
    return frame[frame["split"] == "train"]


def run_train_bnn(cfg: DictConfig, store: ArtifactStore | None = None) -> str:
    """Train the groups configured in ``cfg.bnn`` on ``cfg.dataset``; returns the model id."""
    store = store or ArtifactStore(cfg.paths.root)
    bnn_cfg: BNNConfig = OmegaConf.to_object(cfg.bnn)
    frame, data_manifest = store.load_dataset(str(cfg.dataset))
    dataset_id = data_manifest["id"]
    identity = {"bnn": OmegaConf.to_container(cfg.bnn, resolve=True), "dataset": dataset_id,
                "seed": int(cfg.seed), "drop_nonfinite": bool(cfg.drop_nonfinite)}
    model_id = content_id(KIND, identity)
    if store.exists(KIND, model_id):
        store.verify(KIND, model_id)
        print(f"model {model_id} already exists for this config and dataset; reusing it")
        print(model_id)
        return model_id
    store.require_writable(KIND, model_id)  # before the training
    train = train_split(frame)
    settings = bnn_cfg.train
    train_cfg = TrainConfig(max_epochs=settings.max_epochs, batch_size=settings.batch_size,
                            lr=settings.lr, lr_final=settings.lr_final,
                            val_fraction=settings.val_fraction, patience=settings.patience,
                            min_delta=settings.min_delta)
    groups: dict[str, LearnedGroup] = {}
    timings: dict[str, float] = {}
    laplace_timings: dict[str, float] = {}
    with make_progress() as progress:
        for name in ("kinematic", "dynamic"):
            group: NetworkGroupConfig = getattr(bnn_cfg, name)
            columns = resolve_columns(name, group, [str(c) for c in frame.columns])
            if columns is None:
                progress.console.print(f"[yellow]{name}: no target columns in the dataset; "
                                       "group skipped")
                continue
            used = columns.inputs + columns.targets + columns.baseline
            rows = train[finite_rows(train, used, f"dataset {dataset_id}",
                                     bool(cfg.drop_nonfinite))]
            x, y = group_arrays(rows, columns)
            std = _noise_std(name, group, data_manifest)
            try:
                spec = BNNSpec(n_inputs=x.shape[1], hidden=tuple(group.hidden),
                               n_networks=y.shape[1], prior_precision=group.prior_precision,
                               noise_var=std**2, learn_noise=group.learn_noise,
                               rho_init=group.rho_init, input_names=tuple(columns.inputs),
                               output_names=tuple(columns.targets))
                start = time.perf_counter()
                bnn = train_bnn_group(x, y, spec, train_cfg, seed=int(cfg.seed),
                                      progress=progress, name=name)
                timings[name] = time.perf_counter() - start
                start = time.perf_counter()
                bnn = fit_laplace(bnn, x, y, bnn_cfg.laplace)
                bnn = dataclasses.replace(bnn, default_posterior=bnn_cfg.posterior)
                laplace_timings[name] = time.perf_counter() - start
            except ValueError as exc:
                raise UserError(f"bnn.{name}: {exc}") from None
            progress.console.print(_laplace_line(name, bnn.info["laplace"]))
            groups[name] = LearnedGroup(bnn, columns)
    manifest = {
        "lineage": {"dataset": dataset_id},
        "robot": data_manifest.get("robot", {}),
        "dataset_config": {k: data_manifest.get("config", {}).get(k)
                           for k in ("robot", "noise")},
        "seed": int(cfg.seed),
        "training_seconds": timings,
        "laplace_seconds": laplace_timings,
        "default_posterior": bnn_cfg.posterior,
        "laplace": {name: {k: v for k, v in g.bnn.info["laplace"].items()
                           if k != "truncation"} for name, g in groups.items()},
        "config": identity,
    }
    write_model(store, model_id, groups, manifest)
    total = sum(timings.values())
    print(f"trained {sum(g.bnn.n_networks for g in groups.values())} networks in "
          f"{total:.1f} s ({', '.join(f'{k} {v:.1f} s' for k, v in timings.items())}), "
          f"Laplace fits {sum(laplace_timings.values()):.1f} s; default posterior "
          f"{bnn_cfg.posterior}")
    print(model_id)
    return model_id
