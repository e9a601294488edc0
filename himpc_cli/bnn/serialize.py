"""Portable (pickle-free) state of a :class:`TrainedBNN`: flat float64 arrays + JSON metadata.

Array names (E = n_networks, l = layer index from 0):
    ``layer{l}.w_mu``, ``layer{l}.w_sigma``  (E, fan_in, fan_out)
    ``layer{l}.b_mu``, ``layer{l}.b_sigma``  (E, fan_out)
    ``norm.x_mean``, ``norm.x_std`` (n_inputs,); ``norm.y_mean``, ``norm.y_std`` (E,)
    ``noise_var`` (E,) beta^-1 physical units^2; ``best_epoch`` (E,)
    ``curves.<name>`` (n_epochs, E) for name in TrainingCurves.NAMES
Suited to ``numpy.savez`` (load with ``allow_pickle=False``). ``meta`` holds the format
version, the spec, the training config, the seed and the training info.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from .model import TrainedBNN
from .spec import BNNSpec, TrainConfig, TrainingCurves

FORMAT = "himpc.bnn"
FORMAT_VERSION = 1


def to_state(tb: TrainedBNN) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    """Flatten ``tb`` into (arrays, meta); arrays are float64, meta is JSON-able."""
    arrays: dict[str, np.ndarray] = {}
    for i in range(len(tb.w_mu)):
        arrays[f"layer{i}.w_mu"] = tb.w_mu[i]
        arrays[f"layer{i}.w_sigma"] = tb.w_sigma[i]
        arrays[f"layer{i}.b_mu"] = tb.b_mu[i]
        arrays[f"layer{i}.b_sigma"] = tb.b_sigma[i]
    arrays["norm.x_mean"] = tb.x_mean
    arrays["norm.x_std"] = tb.x_std
    arrays["norm.y_mean"] = tb.y_mean
    arrays["norm.y_std"] = tb.y_std
    arrays["noise_var"] = tb.noise_var
    arrays["best_epoch"] = tb.best_epoch
    for name in TrainingCurves.NAMES:
        arrays[f"curves.{name}"] = getattr(tb.curves, name)
    arrays = {k: np.array(v, dtype=np.float64, copy=True) for k, v in arrays.items()}
    meta = {
        "format": FORMAT,
        "format_version": FORMAT_VERSION,
        "spec": tb.spec.to_dict(),
        "train_cfg": tb.train_cfg.to_dict(),
        "seed": int(tb.seed),
        "n_epochs": int(tb.curves.n_epochs),
        "info": tb.info,
    }
    return arrays, meta


def expected_shapes(spec: BNNSpec, n_epochs: int) -> dict[str, tuple[int, ...]]:
    """Name -> shape of every array the state of ``spec`` must contain."""
    e = spec.n_networks
    shapes: dict[str, tuple[int, ...]] = {}
    for i, (fi, fo) in enumerate(spec.layer_shapes):
        shapes[f"layer{i}.w_mu"] = (e, fi, fo)
        shapes[f"layer{i}.w_sigma"] = (e, fi, fo)
        shapes[f"layer{i}.b_mu"] = (e, fo)
        shapes[f"layer{i}.b_sigma"] = (e, fo)
    shapes["norm.x_mean"] = (spec.n_inputs,)
    shapes["norm.x_std"] = (spec.n_inputs,)
    shapes["norm.y_mean"] = (e,)
    shapes["norm.y_std"] = (e,)
    shapes["noise_var"] = (e,)
    shapes["best_epoch"] = (e,)
    for name in TrainingCurves.NAMES:
        shapes[f"curves.{name}"] = (n_epochs, e)
    return shapes


_POSITIVE = ("w_sigma", "b_sigma", "norm.x_std", "norm.y_std", "noise_var")


def _meta_field(meta: dict[str, Any], key: str) -> Any:
    if key not in meta:
        raise ValueError(f"BNN artifact metadata: missing key {key!r}")
    return meta[key]


def from_state(arrays: dict[str, np.ndarray], meta: dict[str, Any]) -> TrainedBNN:
    """Validate (arrays, meta) and rebuild the :class:`TrainedBNN`.

    Raises:
        ValueError: one line naming the bad entry (missing/unexpected key, wrong shape,
            non-numeric, NaN/inf, non-positive std, bad metadata).
    """
    if not isinstance(meta, dict):
        # ValueError (not TypeError): every bad-artifact case raises ValueError for the CLI
        raise ValueError("BNN artifact metadata: expected a JSON object")  # noqa: TRY004
    fmt = _meta_field(meta, "format")
    if fmt != FORMAT:
        raise ValueError(f"BNN artifact metadata: format is {fmt!r}, expected {FORMAT!r}")
    ver = _meta_field(meta, "format_version")
    if ver != FORMAT_VERSION:
        raise ValueError(f"BNN artifact metadata: unsupported format_version {ver!r}")
    try:
        spec = BNNSpec.from_dict(_meta_field(meta, "spec"))
        cfg = TrainConfig.from_dict(_meta_field(meta, "train_cfg"))
    except (TypeError, ValueError) as exc:
        raise ValueError(f"BNN artifact metadata: {exc}") from None
    n_epochs = _meta_field(meta, "n_epochs")
    if not isinstance(n_epochs, int) or n_epochs < 0:
        raise ValueError(f"BNN artifact metadata: bad n_epochs {n_epochs!r}")

    shapes = expected_shapes(spec, n_epochs)
    unexpected = sorted(set(arrays) - set(shapes))
    if unexpected:
        raise ValueError(f"BNN artifact: unexpected array {unexpected[0]!r}")
    checked: dict[str, np.ndarray] = {}
    for key, shape in shapes.items():
        if key not in arrays:
            raise ValueError(f"BNN artifact: missing array {key!r}")
        try:
            a = np.asarray(arrays[key], dtype=np.float64)
        except (TypeError, ValueError):
            raise ValueError(f"BNN artifact: array {key!r} is not numeric") from None
        if a.shape != shape:
            raise ValueError(f"BNN artifact: array {key!r} has shape {a.shape}, expected {shape}")
        finite = np.isfinite(a)
        if key == "curves.val_rmse":
            finite |= np.isnan(a)  # epochs without validation are NaN
        if not finite.all():
            raise ValueError(f"BNN artifact: array {key!r} contains NaN or inf")
        if key.endswith(_POSITIVE) and not (a > 0).all():
            raise ValueError(f"BNN artifact: array {key!r} must be strictly positive")
        checked[key] = a

    n_layers = len(spec.layer_shapes)
    return TrainedBNN(
        spec=spec,
        train_cfg=cfg,
        w_mu=[checked[f"layer{i}.w_mu"] for i in range(n_layers)],
        w_sigma=[checked[f"layer{i}.w_sigma"] for i in range(n_layers)],
        b_mu=[checked[f"layer{i}.b_mu"] for i in range(n_layers)],
        b_sigma=[checked[f"layer{i}.b_sigma"] for i in range(n_layers)],
        x_mean=checked["norm.x_mean"],
        x_std=checked["norm.x_std"],
        y_mean=checked["norm.y_mean"],
        y_std=checked["norm.y_std"],
        noise_var=checked["noise_var"],
        curves=TrainingCurves(**{n: checked[f"curves.{n}"] for n in TrainingCurves.NAMES}),
        best_epoch=checked["best_epoch"].astype(np.int64),
        seed=int(_meta_field(meta, "seed")),
        info=dict(meta.get("info", {})),
    )
