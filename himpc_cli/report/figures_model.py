"""Figures of a model evaluation: calibration curves and predicted vs measured (matplotlib
figures; ``report.png.figure_files`` writes them)."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from himpc_cli.evaluation.metrics import GroupPrediction  # noqa: E402


def coverage_curves_figure(
    panels: dict[str, tuple[np.ndarray, np.ndarray, list[str]]],
) -> plt.Figure:
    """One panel per title: observed vs nominal central-interval coverage per output.
    ``panels[title] = (levels (L,), observed (L, E), output labels)``."""
    fig, axes = plt.subplots(1, len(panels), figsize=(4.2 * len(panels), 4), squeeze=False)
    for ax, (title, (levels, observed, labels)) in zip(axes[0], panels.items(), strict=True):
        ax.plot([0, 1], [0, 1], "k--", lw=1, label="ideal")
        for e, label in enumerate(labels):
            ax.plot(levels, observed[:, e], marker=".", lw=1, label=label)
        ax.set(
            title=title,
            xlabel="nominal coverage",
            ylabel="observed coverage",
            xlim=(0, 1),
            ylim=(0, 1),
        )
        ax.legend(fontsize=7)
        ax.grid(alpha=0.3)
    fig.tight_layout()
    return fig


def calibration_figure(curves: dict[str, tuple[np.ndarray, np.ndarray, list[str]]]) -> plt.Figure:
    """One panel per group: observed vs nominal central-interval coverage per output.
    ``curves[group] = (levels (L,), observed (L, E), output labels)``."""
    return coverage_curves_figure(
        {f"{name} model (test set)": curve for name, curve in curves.items()}
    )


def predicted_vs_measured_figure(
    preds: dict[str, tuple[GroupPrediction, list[str], float, str]],
) -> plt.Figure:
    """Scatter of prediction vs measurement per output on the test set, one row per group.
    ``preds[group] = (prediction, labels, scale, unit)``."""
    n_cols = max(len(labels) for _, labels, _, _ in preds.values())
    fig, axes = plt.subplots(
        len(preds), n_cols, figsize=(2.8 * n_cols, 2.8 * len(preds)), squeeze=False
    )
    for row, (name, (pred, labels, scale, unit)) in enumerate(preds.items()):
        for e in range(n_cols):
            ax = axes[row, e]
            if e >= len(labels):
                ax.axis("off")
                continue
            measured, mean = pred.measured[:, e] * scale, pred.mean[:, e] * scale
            lo, hi = float(min(measured.min(), mean.min())), float(max(measured.max(), mean.max()))
            ax.plot([lo, hi], [lo, hi], "k--", lw=0.8)
            ax.scatter(measured, mean, s=2, alpha=0.4, rasterized=True)
            ax.set_title(f"{name}: {labels[e]}", fontsize=8)
            ax.set_xlabel(f"measured [{unit}]", fontsize=7)
            ax.set_ylabel(f"predicted [{unit}]", fontsize=7)
            ax.tick_params(labelsize=6)
    fig.tight_layout()
    return fig
