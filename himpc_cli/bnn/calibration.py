"""Per-output σ calibration of a trained group, fitted on validation rows.

Two scales per output e, each fitted so that the ±k σ interval (``level`` k, default 2)
covers its nominal share P(|Z| ≤ k) of the validation rows (r the residuals):

* the epistemic scale c_e: σ²_e(x) = β⁻¹_e + c_e² σ²_epi,e(x) (the model's error beyond the
  noise, e.g. on a motion pattern it did not see, is put where the posterior says the
  model is unsure), :func:`fit_epistemic_scale`; 0 where β⁻¹ alone covers more;
* the scale s_e of the whole σ: σ_cal,e(x) = s_e σ_e(x), the P(|Z| ≤ k) quantile of
  |r_e| / σ_e divided by k (:func:`fit_scale`; < 1 where even β⁻¹ alone over-covers).

The scale is folded into the stored posterior, so every consumer (``predict``, the CasADi
export the MPC uses, the batched variance) sees the calibrated σ without knowing about it:
σ² = β⁻¹ + gᵀ Σ g becomes s² β⁻¹ + gᵀ (f² Σ) g with f = s c, i.e. β⁻¹ → s² β⁻¹, the
mean-field stds σ_w → f σ_w, and for the Laplace posterior Σ = (λ + α)⁻¹ → f²(λ + α)⁻¹,
i.e. λ → λ / f² and α → α / f². ``info['calibration']`` records the scales, so
:func:`uncalibrated` gives the model before calibration back.
"""

from __future__ import annotations

import dataclasses
from statistics import NormalDist
from typing import Any

import numpy as np

from .laplace import LaplacePosterior
from .model import TrainedBNN

INFO_KEY = "calibration"
"""Key of ``TrainedBNN.info`` recording the applied scale."""


def nominal(k: float) -> float:
    """P(|Z| ≤ k) of a standard normal Z."""
    return 2.0 * NormalDist().cdf(k) - 1.0


def fit_scale(resid: np.ndarray, var: np.ndarray, level: float = 2.0) -> np.ndarray:
    """Scale s (E,) per output from validation residuals ``resid`` (N, E) and predictive
    variances ``var`` (N, E) (any consistent units): the P(|Z| ≤ level) quantile of
    |r| / σ divided by ``level``. ``ValueError`` on empty, non-finite or non-positive input."""
    r = np.asarray(resid, dtype=float)
    v = np.asarray(var, dtype=float)
    if r.ndim != 2 or r.shape != v.shape or r.shape[0] < 2:
        raise ValueError(f"calibration needs matching (N≥2, E) arrays, got {r.shape}, {v.shape}")
    if not (np.isfinite(r).all() and np.isfinite(v).all() and (v > 0).all()):
        raise ValueError("calibration: residuals and variances must be finite, variances > 0")
    if level <= 0:
        raise ValueError(f"calibration level must be > 0, got {level}")
    z = np.abs(r) / np.sqrt(v)
    scale = np.quantile(z, nominal(level), axis=0) / level
    return np.maximum(scale, 1e-6)


def coverages(resid: np.ndarray, var: np.ndarray, levels: tuple[float, ...] = (1, 2, 3)) -> dict:
    """Observed ±kσ coverage per output (lists of E floats) for k in ``levels``."""
    z = np.abs(np.asarray(resid)) / np.sqrt(np.asarray(var))
    return {f"{k:g}sigma": np.mean(z <= k, axis=0).tolist() for k in levels}


def fit_epistemic_scale(
    resid: np.ndarray, epistemic: np.ndarray, noise_var: np.ndarray, level: float = 2.0
) -> np.ndarray:
    """Scale c (E,) of the epistemic std per output: with σ² = β⁻¹ + c² σ²_epi the
    ±``level``σ interval covers P(|Z| ≤ level) of the rows (``resid``, ``epistemic`` (N, E),
    ``noise_var`` β⁻¹ (E,)); 0 where β⁻¹ alone already covers more (bisection on log c)."""
    r = np.abs(np.asarray(resid, dtype=float))
    epi = np.maximum(np.asarray(epistemic, dtype=float), 0.0)
    nv = np.asarray(noise_var, dtype=float) * np.ones(r.shape[1])
    target = nominal(level)
    out = np.zeros(r.shape[1])
    for e in range(r.shape[1]):

        def cov(c: float, e: int = e) -> float:
            return float(np.mean(r[:, e] <= level * np.sqrt(nv[e] + c**2 * epi[:, e])))

        if cov(0.0) >= target:
            continue
        lo, hi = -6.0, 6.0  # log10 c
        if cov(10.0**hi) < target:
            out[e] = 10.0**hi
            continue
        for _ in range(60):
            mid = 0.5 * (lo + hi)
            lo, hi = (mid, hi) if cov(10.0**mid) < target else (lo, mid)
        out[e] = 10.0**hi
    return out


def _rescaled(bnn: TrainedBNN, noise: np.ndarray, epistemic: np.ndarray) -> TrainedBNN:
    """``bnn`` with β⁻¹ multiplied by ``noise``² and the epistemic variance by
    ``epistemic``² (both (E,))."""
    f = np.asarray(epistemic, dtype=float)
    lap = bnn.laplace
    if lap is not None:
        f2 = f**2
        lap = LaplacePosterior(
            alpha=lap.alpha / f2,
            gamma=lap.gamma,
            log_evidence=lap.log_evidence,
            iterations=lap.iterations,
            rank=lap.rank,
            ggn_eigvals=lap.ggn_eigvals / f2[:, None],
            eigvecs=lap.eigvecs,
            n_data=lap.n_data,
            report=lap.report,
        )
    return dataclasses.replace(
        bnn,
        w_sigma=[w * f[:, None, None] for w in bnn.w_sigma],
        b_sigma=[b * f[:, None] for b in bnn.b_sigma],
        noise_var=bnn.noise_var * np.asarray(noise, dtype=float) ** 2,
        laplace=lap,
        info=dict(bnn.info),
    )


def calibrated(
    bnn: TrainedBNN,
    scale: np.ndarray,
    record: dict[str, Any],
    epistemic_scale: np.ndarray | None = None,
) -> TrainedBNN:
    """``bnn`` with σ² = scale² (β⁻¹ + epistemic_scale² σ²_epi) folded into its posteriors
    (``scale``, ``epistemic_scale`` (E,) > 0; the latter 1 when None); ``record``
    (JSON-able: how the scales were fitted, coverage before/after) is stored with them in
    ``info['calibration']``. ``ValueError`` if ``bnn`` is calibrated already."""
    if INFO_KEY in bnn.info:
        raise ValueError("the model is calibrated already")
    s = np.asarray(scale, dtype=float)
    c = np.ones_like(s) if epistemic_scale is None else np.asarray(epistemic_scale, dtype=float)
    for name, v in (("scale", s), ("epistemic scale", c)):
        if v.shape != (bnn.n_networks,) or not (np.isfinite(v).all() and (v > 0).all()):
            raise ValueError(
                f"calibration {name} must be {bnn.n_networks} positive values, got {v}"
            )
    out = _rescaled(bnn, s, s * c)
    out.info[INFO_KEY] = {**record, "scale": s.tolist(), "epistemic_scale": c.tolist()}
    return out


def calibration_scale(bnn: TrainedBNN) -> np.ndarray | None:
    """The scale of the whole σ folded into ``bnn`` (E,), None if it is not calibrated."""
    entry = bnn.info.get(INFO_KEY)
    return None if entry is None else np.asarray(entry["scale"], dtype=float)


def uncalibrated(bnn: TrainedBNN) -> TrainedBNN:
    """``bnn`` as it was before :func:`calibrated` (itself if it is not calibrated)."""
    entry = bnn.info.get(INFO_KEY)
    if entry is None:
        return bnn
    s = np.asarray(entry["scale"], dtype=float)
    c = np.asarray(entry.get("epistemic_scale", np.ones_like(s)), dtype=float)
    out = _rescaled(bnn, 1.0 / s, 1.0 / (s * c))
    del out.info[INFO_KEY]
    return out
