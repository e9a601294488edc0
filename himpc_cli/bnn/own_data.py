"""Training defaults for imported data (a user's robot), and the seeds and calibration
they add to ``train-bnn``.

The paper's settings (``conf/bnn/micro_iges.yaml``: one 1×20 network per axis, 300
epochs, random validation rows) suit the paper's simulated robot; on a user's robot they
under-fit and mis-state σ. ``own_data.mode=auto`` (the default) therefore replaces, for a
dataset imported with ``himpc import-data`` only, every ``bnn`` setting that still has its
schema default by the value below (a setting you give keeps your value):

* ``bnn.<group>.hidden_candidates`` → ``own_data.hidden_candidates`` (1×20 … 3×128),
  chosen by ``bnn.train.select_by``;
* ``bnn.train.max_epochs`` → ``own_data.max_epochs`` (a cap: early stopping on the
  validation part decides the length);
* with a ``trajectory`` column holding ≥ ``own_data.min_patterns`` motion patterns:
  ``bnn.train.val_split`` → ``by_trajectory`` and ``bnn.train.refit`` → true.

Then every group is trained with ``own_data.seeds`` seeds (seed, seed+1, …): the
architecture is chosen with the first; each seed trains the chosen architecture with its
own validation part (by trajectory: other motion patterns per seed), which gives the seed
spread (RMSE, ±kσ coverage on the held-out part) and, for a learned noise, β⁻¹: the mean
of the seeds' maximum-likelihood values on their held-out parts. The model kept is the
first seed's, refitted on every training row with that β⁻¹ fixed when ``refit``. With
``own_data.calibrate`` its σ is calibrated per output (``bnn/calibration.py``) on the
seeds' pooled validation rows, with the kept β⁻¹ and each validation model's epistemic
variance: ``own_data.calibration=total`` scales the whole σ so that the
±``calibration_level``σ interval covers its nominal share; ``epistemic`` first scales the
epistemic part (never below 1) and then the whole σ for what remains. The Laplace
posterior is fitted only for networks of at most ``laplace_max_params`` parameters (its
cost grows with the cube of their number).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from .calibration import calibrated, coverages, fit_epistemic_scale, fit_scale
from .model import TrainedBNN
from .own_data_config import OwnDataSettings
from .selection import Candidate, select_architecture
from .spec import BNNSpec, TrainConfig
from .train import validation_indices

TrainFn = Callable[[BNNSpec, int, "np.ndarray | None"], TrainedBNN]
"""(spec, seed, validation groups or None) → a trained group."""


@dataclass
class SeedResult:
    """One seed's validation model and its held-out rows."""

    seed: int
    bnn: TrainedBNN
    val: np.ndarray
    held_out: list[Any]


def train_seeds(
    x: np.ndarray,
    y: np.ndarray,
    spec: BNNSpec,
    candidates: list[tuple[int, ...]],
    train_cfg: TrainConfig,
    seed: int,
    select_by: str,
    train: TrainFn,
    val_groups: np.ndarray | None,
    refit: bool,
    settings: OwnDataSettings,
    laplace: Callable[[TrainedBNN], TrainedBNN],
) -> tuple[TrainedBNN, dict[str, Any], list[Candidate] | None]:
    """Train the group on physical x (N, d), y (N, E) with ``settings.seeds`` seeds (see
    the module docstring); returns the kept model (Laplace fitted if small enough,
    calibrated if asked), its record for the model manifest (``seeds``: per seed the held-
    out patterns, validation RMSE and ±1/2/3σ coverage before/after calibration;
    ``calibration``) and the architecture candidates tried (None without candidates)."""
    seeds = [seed + k for k in range(settings.seeds)]
    tried: list[Candidate] | None = None
    if candidates:
        best, tried = select_architecture(
            x,
            y,
            spec,
            candidates,
            train_cfg,
            seed,
            select_by,
            lambda s: train(s, seed, val_groups),
            lambda b: b,
            val_groups,
        )
        first = best.bnn
    else:
        first = train(spec, seed, val_groups)
    chosen = first.spec
    results = []
    for k, s in enumerate(seeds):
        bnn = first if k == 0 else train(chosen, s, val_groups)
        val = validation_indices(x.shape[0], train_cfg, s, val_groups)
        held = [] if val_groups is None else sorted(np.unique(val_groups[val]).tolist())
        results.append(SeedResult(s, bnn, val, held))
    if spec.learn_noise:  # the seeds' maximum-likelihood β⁻¹ on their held-out parts
        noise = np.mean([r.bnn.noise_var for r in results], axis=0)
    else:
        noise = np.asarray(chosen.noise_var_tuple(), dtype=float) * np.ones(chosen.n_networks)
    if refit:  # every training row, with that β⁻¹ fixed
        fixed = tuple(float(v) for v in noise)
        kept = train(dataclasses.replace(chosen, noise_var=fixed, learn_noise=False), seed, None)
    else:
        kept = dataclasses.replace(first, noise_var=noise)
    if chosen.n_params <= settings.laplace_max_params:
        kept = laplace(kept)
    resid, epi = [], []
    for r in results:
        pred = r.bnn.predict(x[r.val], posterior="meanfield")
        resid.append(y[r.val] - pred.mean)
        epi.append(pred.epistemic_var)
    all_res, all_epi = np.concatenate(resid), np.concatenate(epi)
    scale = np.ones(chosen.n_networks)
    epi_scale = np.ones(chosen.n_networks)
    if settings.calibrate:
        level = settings.calibration_level
        if settings.calibration == "epistemic":
            epi_scale = np.maximum(fit_epistemic_scale(all_res, all_epi, noise, level), 1.0)
        scale = fit_scale(all_res, noise + epi_scale**2 * all_epi, level)

    def var_after(ep: np.ndarray) -> np.ndarray:
        return scale**2 * (noise + epi_scale**2 * ep)

    per_seed = []
    for r, res, ep in zip(results, resid, epi, strict=True):
        per_seed.append(
            {
                "seed": r.seed,
                "held_out": r.held_out,
                "val_rows": int(r.val.size),
                "val_rmse": np.sqrt(np.mean(res**2, axis=0)).tolist(),
                "noise_std": np.sqrt(r.bnn.noise_var).tolist(),
                "epochs_run": r.bnn.info.get("epochs_run"),
                "coverage_before": coverages(res, noise + ep),
                "coverage_after": coverages(res, var_after(ep)),
            }
        )
    rmse = np.asarray([p["val_rmse"] for p in per_seed])
    record: dict[str, Any] = {
        "hidden": list(chosen.hidden),
        "seeds": per_seed,
        "val_rmse_mean": rmse.mean(axis=0).tolist(),
        "val_rmse_std": (rmse.std(axis=0, ddof=1) if len(seeds) > 1 else 0 * rmse[0]).tolist(),
        "noise_std": np.sqrt(noise).tolist(),
        "laplace": chosen.n_params <= settings.laplace_max_params,
    }
    if settings.calibrate:
        cal = {
            "level": settings.calibration_level,
            "rows": int(all_res.shape[0]),
            "fitted_on": "the seeds' validation rows (their mean-field epistemic variance, "
            "the kept model's β⁻¹)",
            "coverage_before": coverages(all_res, noise + all_epi),
            "coverage_after": coverages(all_res, var_after(all_epi)),
        }
        kept = calibrated(kept, scale, cal, epi_scale)
        record["calibration"] = {
            **cal,
            "scale": scale.tolist(),
            "epistemic_scale": epi_scale.tolist(),
        }
    return kept, record, tried


def seeds_line(name: str, record: dict[str, Any], outputs: list[str], unit: float) -> str:
    """One console line: the seed spread of a group's validation RMSE and ±2σ coverage."""
    per = record["seeds"]
    mean = np.asarray(record["val_rmse_mean"]) * unit
    std = np.asarray(record["val_rmse_std"]) * unit
    cov = np.asarray([p["coverage_after"]["2sigma"] for p in per])
    parts = [
        f"{o} {m:.3g} ± {s:.2g}, ±2σ {c.min():.2f}–{c.max():.2f}"
        for o, m, s, c in zip(outputs, mean, std, cov.T, strict=True)
    ]
    return (
        f"{name} seeds {', '.join(str(p['seed']) for p in per)} (validation RMSE mean ± std "
        f"over seeds, ±2σ range): " + "; ".join(parts)
    )


def calibration_line(name: str, record: dict[str, Any], outputs: list[str]) -> str | None:
    """One console line: the σ scale per output and the pooled ±2σ before → after."""
    cal = record.get("calibration")
    if cal is None:
        return None
    parts = [
        f"{o} epistemic ×{c:.3g}, σ ×{s:.2f} (±2σ {b:.2f} → {a:.2f})"
        for o, c, s, b, a in zip(
            outputs,
            cal["epistemic_scale"],
            cal["scale"],
            cal["coverage_before"]["2sigma"],
            cal["coverage_after"]["2sigma"],
            strict=True,
        )
    ]
    return f"{name} σ calibration on {cal['rows']} validation rows: " + "; ".join(parts)
