"""The ``train-bnn`` stage: fit the kinematic error and dynamic BNNs to a dataset.

Trains on the dataset's train split (its validation part for early stopping is carved out
of it); the test split is left for ``evaluate-model``. β⁻¹ is the injected noise variance
recorded in the dataset manifest unless the config fixes or learns it (paper IV-A-1), or
learned when the dataset records it as to be learned (``models/noise.py``); one line per
group says which noise it trained with and where it came from.
After VI training every network also gets its linearised Laplace / GGN posterior at the VI
mean (``bnn/laplace.py``, fitted on the same rows), so the artifact holds both posteriors
(unless ``bnn.laplace.enabled=false``); ``bnn.posterior`` records which one the model uses
by default. ``hidden_candidates`` choose the architecture (``bnn/selection.py``),
``train.val_split``/``train.refit`` how the validation part is drawn and used. A model
that exists for the config and dataset (its id: the ``bnn`` config, the dataset id, the
seed and ``drop_nonfinite``) is found before any training, verified and reused."""

from __future__ import annotations

import dataclasses
import time
from typing import Any

import numpy as np
import pandas as pd
from omegaconf import DictConfig, OmegaConf

from himpc_cli.bnn import BNNSpec, TrainConfig, fit_laplace, make_progress, train_bnn_group
from himpc_cli.bnn.own_data import calibration_line, seeds_line, train_seeds
from himpc_cli.bnn.own_data_config import OwnDataPlan, OwnDataSettings, applies, with_defaults
from himpc_cli.bnn.selection import Candidate, select_architecture
from himpc_cli.bnn.stage_config import BNNConfig, NetworkGroupConfig
from himpc_cli.errors import UserError
from himpc_cli.evaluation.paper_tests import is_imported
from himpc_cli.models.artifact import KIND, LearnedGroup, write_model
from himpc_cli.models.columns import finite_rows, group_arrays, resolve_columns
from himpc_cli.models.noise import choose_noise, noise_line
from himpc_cli.store import ArtifactStore, content_id


def _epoch_cap_warning(name: str, bnn: Any, max_epochs: int) -> str | None:
    """A warning if training ended at the epoch cap with networks still improving."""
    if not bnn.info.get("hit_epoch_cap"):
        return None
    names = [
        n
        for n, s in zip(bnn.spec.output_names or [], bnn.info["still_improving"], strict=False)
        if s
    ]
    return (
        f"{name}: stopped at the {max_epochs}-epoch cap while {', '.join(names)} still "
        f"improved on the validation part (best epochs "
        f"{', '.join(str(int(e) + 1) for e in bnn.best_epoch)}); raise "
        "bnn.train.max_epochs (the learning-rate schedule does not change with it)"
    )


def _laplace_line(name: str, info: dict[str, Any]) -> str:
    """One console line: α, γ / P and rank per network of a group."""
    parts = [
        f"α {a:.3g} γ {g:.1f}/{info['n_params']} r {r}"
        for a, g, r in zip(info["alpha"], info["gamma"], info["rank"], strict=True)
    ]
    return f"{name} Laplace: " + "; ".join(parts)


def _same(bnn: Any) -> Any:
    return bnn


def _validation_groups(rows: pd.DataFrame, val_split: str, dataset_id: str) -> np.ndarray | None:
    """Motion-pattern label per training row for ``val_split=by_trajectory``."""
    if val_split == "random":
        return None
    if "trajectory" not in rows.columns:
        raise UserError(
            f"bnn.train.val_split=by_trajectory: dataset {dataset_id} has no "
            "trajectory column (import with columns.pattern=<column>)"
        )
    labels = rows["trajectory"].to_numpy()
    if len(np.unique(labels)) < 2:
        raise UserError(
            f"bnn.train.val_split=by_trajectory: the training rows of dataset "
            f"{dataset_id} hold only one trajectory"
        )
    return labels


def _selection_line(name: str, select_by: str, tried: list[Candidate], best: Candidate) -> str:
    label = "val NLL" if select_by == "val_nll" else "−log evidence"
    parts = [f"{list(c.hidden)} {c.score:.4g}" for c in tried]
    return (
        f"{name} architecture by {label} (lower is better): "
        + "; ".join(parts)
        + f" → {list(best.hidden)}"
    )


def train_split(frame: pd.DataFrame) -> pd.DataFrame:
    """Rows of the train split (all rows if the data has no ``split`` column)."""
    if "split" not in frame.columns:
        return frame
    return frame[frame["split"] == "train"]


def model_identity(
    cfg: DictConfig, dataset_id: str, own_data: OwnDataSettings | None = None
) -> dict[str, Any]:
    """The content identity of the model ``cfg`` trains on dataset ``dataset_id`` (the
    model id is ``content_id("models", identity)``); ``own_data``: the own-data settings
    when they apply to the dataset (they are then part of the identity)."""
    identity = {
        "bnn": OmegaConf.to_container(cfg.bnn, resolve=True),
        "dataset": dataset_id,
        "seed": int(cfg.seed),
        "drop_nonfinite": bool(cfg.drop_nonfinite),
    }
    if own_data is not None:
        identity["own_data"] = dataclasses.asdict(own_data)
    return identity


def own_data_settings(cfg: DictConfig) -> OwnDataSettings:
    """``cfg.own_data`` as settings (the defaults when the config has none)."""
    values = cfg.get("own_data") or {}
    return OmegaConf.to_object(OmegaConf.merge(OmegaConf.structured(OwnDataSettings), values))  # type: ignore[return-value]


def _n_patterns(frame: pd.DataFrame) -> int:
    """Distinct motion patterns of the training rows (0 without a trajectory column)."""
    rows = train_split(frame)
    return int(rows["trajectory"].nunique()) if "trajectory" in rows.columns else 0


def run_train_bnn(cfg: DictConfig, store: ArtifactStore | None = None) -> str:
    """Train the groups configured in ``cfg.bnn`` on ``cfg.dataset``; returns the model id."""
    store = store or ArtifactStore(cfg.paths.root)
    bnn_cfg: BNNConfig = OmegaConf.to_object(cfg.bnn)
    frame, data_manifest = store.load_dataset(str(cfg.dataset))
    dataset_id = data_manifest["id"]
    settings_own = own_data_settings(cfg)
    plan: OwnDataPlan | None = None
    if applies(settings_own, is_imported(data_manifest)):
        bnn_cfg, plan = with_defaults(bnn_cfg, settings_own, _n_patterns(frame))
    identity = model_identity(cfg, dataset_id, settings_own if plan is not None else None)
    model_id = content_id(KIND, identity)
    if store.exists(KIND, model_id):
        store.verify(KIND, model_id)
        print(f"model {model_id} exists: reused (nothing computed)")
        print(model_id)
        return model_id
    store.require_writable(KIND, model_id)  # before the training
    train = train_split(frame)
    settings = bnn_cfg.train
    train_cfg = TrainConfig(
        max_epochs=settings.max_epochs,
        batch_size=settings.batch_size,
        lr=settings.lr,
        lr_final=settings.lr_final,
        lr_decay_epochs=settings.lr_decay_epochs,
        val_fraction=settings.val_fraction,
        patience=settings.patience,
        min_delta=settings.min_delta,
    )
    groups: dict[str, LearnedGroup] = {}
    selections: dict[str, Any] = {}
    refits: dict[str, Any] = {}
    warnings: list[str] = []
    timings: dict[str, float] = {}
    laplace_timings: dict[str, float] = {}
    noises: dict[str, dict[str, Any]] = {}
    seed_records: dict[str, Any] = {}
    with make_progress() as progress:
        for name in ("kinematic", "dynamic"):
            group: NetworkGroupConfig = getattr(bnn_cfg, name)
            columns = resolve_columns(
                name,
                group,
                [str(c) for c in frame.columns],
                data_manifest.get("column_aliases") or {},
            )
            if columns is None:
                progress.console.print(
                    f"[yellow]{name}: no target columns in the dataset; group skipped"
                )
                continue
            used = columns.inputs + columns.targets + columns.baseline
            rows = train[
                finite_rows(train, used, f"dataset {dataset_id}", bool(cfg.drop_nonfinite))
            ]
            x, y = group_arrays(rows, columns)
            val_groups = _validation_groups(rows, settings.val_split, dataset_id)
            chosen = choose_noise(name, group, data_manifest, y.shape[1])
            try:
                spec = BNNSpec(
                    n_inputs=x.shape[1],
                    hidden=tuple(group.hidden),
                    n_networks=y.shape[1],
                    prior_precision=group.prior_precision,
                    noise_var=chosen.var,
                    learn_noise=chosen.learn,
                    rho_init=group.rho_init,
                    input_names=tuple(columns.inputs),
                    output_names=tuple(columns.targets),
                )

                def train_net(
                    spec: BNNSpec, x=x, y=y, name=name, val_groups=val_groups, seed=None
                ) -> Any:
                    start = time.perf_counter()
                    bnn = train_bnn_group(
                        x,
                        y,
                        spec,
                        train_cfg,
                        seed=int(cfg.seed) if seed is None else int(seed),
                        progress=progress,
                        name=f"{name} {spec.hidden}",
                        groups=val_groups,
                    )
                    timings[name] = timings.get(name, 0.0) + time.perf_counter() - start
                    return bnn

                def laplace(bnn: Any, x=x, y=y, name=name) -> Any:
                    if not bnn_cfg.laplace.enabled:
                        return bnn
                    start = time.perf_counter()
                    bnn = fit_laplace(bnn, x, y, bnn_cfg.laplace)
                    laplace_timings[name] = (
                        laplace_timings.get(name, 0.0) + time.perf_counter() - start
                    )
                    return dataclasses.replace(bnn, default_posterior=bnn_cfg.posterior)

                refit = settings.refit and val_groups is not None
                finish = laplace if not refit or settings.select_by == "evidence" else _same
                if plan is not None:

                    def train_seed(spec: BNNSpec, seed: int, groups: Any, net=train_net) -> Any:
                        return net(spec, val_groups=groups, seed=seed)

                    bnn, record, tried = train_seeds(
                        x,
                        y,
                        spec,
                        [tuple(h) for h in group.hidden_candidates],
                        train_cfg,
                        int(cfg.seed),
                        settings.select_by,
                        train_seed,
                        val_groups,
                        refit,
                        plan.settings,
                        laplace,
                    )
                    seed_records[name] = record
                    if tried is not None:
                        best = next(c for c in tried if list(c.hidden) == record["hidden"])
                        selections[name] = {
                            "select_by": settings.select_by,
                            "chosen": record["hidden"],
                            "candidates": [c.summary() for c in tried],
                        }
                        progress.console.print(
                            _selection_line(name, settings.select_by, tried, best)
                        )
                    if refit:
                        refits[name] = {
                            "noise_std": record["noise_std"],
                            "hidden": record["hidden"],
                        }
                    unit = 1e3 if name == "kinematic" else 1.0
                    for text in (
                        seeds_line(name, record, list(columns.targets), unit),
                        calibration_line(name, record, list(columns.targets)),
                    ):
                        if text:
                            progress.console.print(text, highlight=False, soft_wrap=True)
                elif group.hidden_candidates:
                    best, tried = select_architecture(
                        x,
                        y,
                        spec,
                        [tuple(h) for h in group.hidden_candidates],
                        train_cfg,
                        int(cfg.seed),
                        settings.select_by,
                        train_net,
                        finish,
                        val_groups,
                    )
                    bnn = best.bnn
                    selections[name] = {
                        "select_by": settings.select_by,
                        "chosen": list(best.hidden),
                        "candidates": [c.summary() for c in tried],
                    }
                    progress.console.print(_selection_line(name, settings.select_by, tried, best))
                else:
                    bnn = finish(train_net(spec))
                if refit and plan is None:
                    # the architecture and β⁻¹ judged on unseen patterns; the weights
                    # from all patterns (early stopping on random rows)
                    noise = tuple(float(v) for v in bnn.noise_var)
                    refits[name] = {
                        "noise_std": [v**0.5 for v in noise],
                        "hidden": list(bnn.spec.hidden),
                    }
                    bnn = laplace(
                        train_net(
                            dataclasses.replace(bnn.spec, noise_var=noise, learn_noise=False),
                            val_groups=None,
                        )
                    )
            except ValueError as exc:
                raise UserError(f"bnn.{name}: {exc}") from None
            warning = _epoch_cap_warning(name, bnn, settings.max_epochs)
            if warning:
                warnings.append(warning)
                progress.console.print(f"[yellow]warning: {warning}")
            if "laplace" in bnn.info:
                progress.console.print(_laplace_line(name, bnn.info["laplace"]))
            line = noise_line(
                name, chosen, bnn.noise_var, list(columns.targets), refit and plan is None
            )
            noises[name] = {
                "std": np.sqrt(np.asarray(bnn.noise_var, dtype=float)).tolist(),
                "learned": chosen.learn,
                "origin": chosen.origin,
            }
            progress.console.print(line, highlight=False, soft_wrap=True)
            groups[name] = LearnedGroup(bnn, columns)
    manifest = {
        "lineage": {"dataset": dataset_id},
        "robot": data_manifest.get("robot", {}),
        "dataset_config": {k: data_manifest.get("config", {}).get(k) for k in ("robot", "noise")},
        "seed": int(cfg.seed),
        "training_seconds": timings,
        "laplace_seconds": laplace_timings,
        "default_posterior": bnn_cfg.posterior,
        "architecture_selection": selections,
        "refit": refits,
        "noise": noises,
        "epochs_run": {name: g.bnn.info.get("epochs_run") for name, g in groups.items()},
        "warnings": warnings,
        "own_data": None if plan is None else {"applied": plan.applied, "groups": seed_records},
        "laplace": {
            name: {k: v for k, v in g.bnn.info["laplace"].items() if k != "truncation"}
            for name, g in groups.items()
            if "laplace" in g.bnn.info
        },
        "config": identity,
    }
    write_model(store, model_id, groups, manifest)
    total = sum(timings.values())
    print(
        f"trained {sum(g.bnn.n_networks for g in groups.values())} networks in "
        f"{total:.1f} s ({', '.join(f'{k} {v:.1f} s' for k, v in timings.items())}), "
        f"Laplace fits {sum(laplace_timings.values()):.1f} s; default posterior "
        f"{bnn_cfg.posterior}"
    )
    print(model_id)
    return model_id
