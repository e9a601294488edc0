"""Figures of the out-of-distribution tests of a model evaluation (mm on every axis;
matplotlib figures, ``report.png.figure_files`` writes them). The scatters are rasterised
in the PDF (thousands of points)."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402


def selfmotion_figure(points: dict[str, dict[str, np.ndarray]], edges: list[float]) -> plt.Figure:
    """Per posterior: true |error| and σ_P of every scan point vs its distance from the
    data, with the binned medians. ``points[posterior] = {distance, error_norm,
    sigma_norm}`` ((K,), metres); ``edges`` the bin edges [data stds]."""
    fig, axes = plt.subplots(
        1, len(points), figsize=(5 * len(points), 4), squeeze=False, sharey=True
    )
    for ax, (name, p) in zip(axes[0], points.items(), strict=True):
        dist, err, sig = p["distance"], p["error_norm"] * 1e3, p["sigma_norm"] * 1e3
        ax.scatter(dist, err, s=3, alpha=0.3, color="C3", label="|error| (points)", rasterized=True)
        ax.scatter(dist, sig, s=3, alpha=0.3, color="C0", label="σ_P (points)", rasterized=True)
        bins = np.searchsorted(np.asarray(edges), dist, side="right") - 1
        centres, med_e, med_s = [], [], []
        for b in range(len(edges)):
            sel = bins == b
            if sel.any():
                centres.append(float(np.median(dist[sel])))
                med_e.append(float(np.median(err[sel])))
                med_s.append(float(np.median(sig[sel])))
        ax.plot(centres, med_e, "-o", color="C3", lw=1.5, label="|error| (bin median)")
        ax.plot(centres, med_s, "-o", color="C0", lw=1.5, label="σ_P (bin median)")
        ax.set_yscale("log")
        ax.set(
            title=f"self-motion scans ({name})",
            xlabel="distance from the data [data std]",
            ylabel="[mm]",
        )
        ax.grid(alpha=0.3, which="both")
        ax.legend(fontsize=7)
    fig.tight_layout()
    return fig


def closedloop_figure(points: dict[str, dict[str, dict[str, np.ndarray]]]) -> plt.Figure:
    """Per posterior: σ_P vs true |error| at every tracking step of every run (log-log),
    with σ = |error| and the band σ/|error| ∈ [0.5, 2]. ``points[posterior][run] =
    {error_norm, sigma_norm, distance}`` ((K,), metres)."""
    fig, axes = plt.subplots(1, len(points), figsize=(5 * len(points), 4.2), squeeze=False)
    for ax, (name, runs) in zip(axes[0], points.items(), strict=True):
        lo, hi = np.inf, 0.0
        for i, (run_id, p) in enumerate(runs.items()):
            err, sig = p["error_norm"] * 1e3, p["sigma_norm"] * 1e3
            ax.scatter(err, sig, s=4, alpha=0.5, color=f"C{i}", label=run_id, rasterized=True)
            lo = min(lo, float(err.min()), float(sig.min()))
            hi = max(hi, float(err.max()), float(sig.max()))
        line = np.array([max(lo, 1e-6), max(hi, 1e-5)])
        ax.plot(line, line, "k-", lw=1, label="σ_P = |error|")
        ax.fill_between(
            line, 0.5 * line, 2 * line, color="k", alpha=0.08, label="σ_P/|error| ∈ [0.5, 2]"
        )
        ax.set(
            xscale="log",
            yscale="log",
            title=f"closed loop ({name})",
            xlabel="true |error| [mm]",
            ylabel="σ_P [mm]",
        )
        ax.grid(alpha=0.3, which="both")
        ax.legend(fontsize=7)
    fig.tight_layout()
    return fig
