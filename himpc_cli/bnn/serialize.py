"""Portable (pickle-free) state of a :class:`TrainedBNN`: flat float64 arrays + JSON metadata.

Array names (E = n_networks, l = layer index from 0):
    ``layer{l}.w_mu``, ``layer{l}.w_sigma``  (E, fan_in, fan_out)
    ``layer{l}.b_mu``, ``layer{l}.b_sigma``  (E, fan_out)
    ``norm.x_mean``, ``norm.x_std`` (n_inputs,); ``norm.y_mean``, ``norm.y_std`` (E,)
    ``noise_var`` (E,) beta^-1 physical units^2; ``best_epoch`` (E,)
    ``curves.<name>`` (n_epochs, E) for name in TrainingCurves.NAMES
    Laplace posterior (format 2, when fitted; P = n_params, normalised units):
    ``laplace.alpha``, ``laplace.gamma``, ``laplace.log_evidence``, ``laplace.iterations``,
    ``laplace.rank`` (E,); ``laplace.ggn_eigvals`` (E, P) descending >= 0;
    ``laplace.eigvecs`` (E, P, P) orthonormal columns
Suited to ``numpy.savez`` (load with ``allow_pickle=False``). ``meta`` holds the format
version, the spec, the training config, the seed, the training info, the default posterior
and (if fitted) ``laplace`` (n_data and the truncation report). Format 1 (before the
Laplace posterior) still loads, as a meanfield-only group.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from .laplace import LaplacePosterior
from .model import TrainedBNN
from .spec import BNNSpec, TrainConfig, TrainingCurves

FORMAT = "himpc.bnn"
FORMAT_VERSION = 2
READABLE_VERSIONS = (1, 2)
LAPLACE_VECTORS = ("alpha", "gamma", "log_evidence", "iterations", "rank")
ORTHONORMAL_TOL = 1e-8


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
    lap = tb.laplace
    if lap is not None:
        for name in LAPLACE_VECTORS:
            arrays[f"laplace.{name}"] = getattr(lap, name)
        arrays["laplace.ggn_eigvals"] = lap.ggn_eigvals
        arrays["laplace.eigvecs"] = lap.eigvecs
    arrays = {k: np.array(v, dtype=np.float64, copy=True) for k, v in arrays.items()}
    meta = {
        "format": FORMAT,
        "format_version": FORMAT_VERSION,
        "spec": tb.spec.to_dict(),
        "train_cfg": tb.train_cfg.to_dict(),
        "seed": int(tb.seed),
        "n_epochs": int(tb.curves.n_epochs),
        "info": tb.info,
        "default_posterior": tb.default_posterior,
        "laplace": None if lap is None else {"n_data": int(lap.n_data), "report": lap.report},
    }
    return arrays, meta


def expected_shapes(
    spec: BNNSpec, n_epochs: int, laplace: bool = False
) -> dict[str, tuple[int, ...]]:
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
    if laplace:
        p = spec.n_params
        for name in LAPLACE_VECTORS:
            shapes[f"laplace.{name}"] = (e,)
        shapes["laplace.ggn_eigvals"] = (e, p)
        shapes["laplace.eigvecs"] = (e, p, p)
    return shapes


_POSITIVE = (
    "w_sigma",
    "b_sigma",
    "norm.x_std",
    "norm.y_std",
    "noise_var",
    "laplace.alpha",
    "laplace.iterations",
)
_NON_NEGATIVE = ("laplace.gamma", "laplace.rank", "laplace.ggn_eigvals")
_INTEGER = ("laplace.iterations", "laplace.rank")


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
    if ver not in READABLE_VERSIONS:
        raise ValueError(f"BNN artifact metadata: unsupported format_version {ver!r}")
    default_posterior = "meanfield"
    lap_meta = None
    if ver >= 2:
        default_posterior = _meta_field(meta, "default_posterior")
        lap_meta = _meta_field(meta, "laplace")
        if lap_meta is not None and not (
            isinstance(lap_meta, dict)
            and isinstance(lap_meta.get("n_data"), int)
            and isinstance(lap_meta.get("report", {}), dict)
        ):
            raise ValueError("BNN artifact metadata: bad 'laplace' entry")
    try:
        spec = BNNSpec.from_dict(_meta_field(meta, "spec"))
        cfg = TrainConfig.from_dict(_meta_field(meta, "train_cfg"))
    except (TypeError, ValueError) as exc:
        raise ValueError(f"BNN artifact metadata: {exc}") from None
    n_epochs = _meta_field(meta, "n_epochs")
    if not isinstance(n_epochs, int) or n_epochs < 0:
        raise ValueError(f"BNN artifact metadata: bad n_epochs {n_epochs!r}")

    shapes = expected_shapes(spec, n_epochs, laplace=lap_meta is not None)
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
        if key in _NON_NEGATIVE and not (a >= 0).all():
            raise ValueError(f"BNN artifact: array {key!r} must be non-negative")
        if key in _INTEGER and not (a == np.round(a)).all():
            raise ValueError(f"BNN artifact: array {key!r} must hold integers")
        checked[key] = a
    laplace = None if lap_meta is None else _laplace(checked, lap_meta)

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
        laplace=laplace,
        default_posterior=_posterior_name(default_posterior, laplace),
    )


def _posterior_name(name: Any, laplace: LaplacePosterior | None) -> str:
    if name not in ("meanfield", "laplace") or (name == "laplace" and laplace is None):
        raise ValueError(f"BNN artifact metadata: bad default_posterior {name!r}")
    return str(name)


def _laplace(checked: dict[str, np.ndarray], lap_meta: dict[str, Any]) -> LaplacePosterior:
    """The Laplace posterior from validated arrays; eigenvectors must be orthonormal."""
    vecs = checked["laplace.eigvecs"]
    eye = np.eye(vecs.shape[1])
    for e in range(vecs.shape[0]):
        if np.max(np.abs(vecs[e].T @ vecs[e] - eye)) > ORTHONORMAL_TOL:
            raise ValueError(
                f"BNN artifact: array 'laplace.eigvecs' of network {e} is not orthonormal"
            )
    return LaplacePosterior(
        alpha=checked["laplace.alpha"],
        gamma=checked["laplace.gamma"],
        log_evidence=checked["laplace.log_evidence"],
        iterations=checked["laplace.iterations"].astype(np.int64),
        rank=checked["laplace.rank"].astype(np.int64),
        ggn_eigvals=checked["laplace.ggn_eigvals"],
        eigvecs=vecs,
        n_data=int(lap_meta["n_data"]),
        report=dict(lap_meta.get("report", {})),
    )
