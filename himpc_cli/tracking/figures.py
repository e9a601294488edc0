"""Figures of a tracking run, as PNG bytes.

* ``path_png`` (paper Fig. 3 style): desired path (black) and actual true tip in the
  x-y plane, and every axis over the control time.
* ``uncertainty_png`` (paper Fig. 4 style): actual tip (full), BNN-predicted tip P̃(θ)
  at the measured θ (dashed) and the ±1σ_P band of the kinematic BNN around it, in the
  x-y plane (discs of radius ‖σ_P,xy‖) and per axis over time.

Only tracking steps are drawn (the approach is not); positions in mm, times in s.
"""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.collections import PatchCollection  # noqa: E402
from matplotlib.patches import Circle  # noqa: E402

from himpc_cli.report.png import figure_png  # noqa: E402
from himpc_cli.tracking.loop import RunRecord  # noqa: E402

MM = 1e3
AXES = ("x", "y", "z")
COLOR = {"himpc": "tab:green", "primary": "tab:blue", "pinv": "tab:orange"}


def _png(fig: plt.Figure) -> bytes:
    return figure_png(fig, dpi=110)


def _axis_panels(fig: plt.Figure) -> list[plt.Axes]:
    """The right-hand column of x, y, z over time panels, labelled and gridded."""
    panels = []
    for i, axis in enumerate(AXES):
        sub = fig.add_subplot(3, 2, 2 * i + 2)
        sub.set_ylabel(f"{axis} (mm)")
        sub.grid(alpha=0.3)
        if i == len(AXES) - 1:
            sub.set_xlabel("t (s)")
        panels.append(sub)
    return panels


def _xyz(record: RunRecord, name: str) -> np.ndarray:
    """Column ``name`` of 3-vectors [m] as (steps, 3) in mm (also for a run without steps)."""
    return np.reshape(record.column(name), (-1, 3)) * MM


def _mean_text(values: np.ndarray) -> str:
    """'0.123 mm', the mean of the finite ``values`` [mm]; 'no steps' for a run without
    tracking steps, 'not finite' when none is finite."""
    if values.size == 0:
        return "no steps"
    finite = values[np.isfinite(values)]
    return f"{finite.mean():.3f} mm" if finite.size else "not finite"


def path_png(record: RunRecord, kind: str, title: str) -> bytes:
    """Desired vs actual path: x-y plane and x, y, z over time."""
    t = record.column("t")
    ref, tip = _xyz(record, "reference"), _xyz(record, "tip_true")
    color = COLOR.get(kind, "tab:red")
    fig = plt.figure(figsize=(11, 5))
    ax = fig.add_subplot(1, 2, 1)
    ax.plot(ref[:, 0], ref[:, 1], "k-", lw=1.5, label="desired")
    ax.plot(tip[:, 0], tip[:, 1], color=color, lw=1.2, label=f"actual ({kind})")
    ax.plot(tip[:1, 0], tip[:1, 1], "o", color=color, ms=4, label="start")
    ax.set(xlabel="x (mm)", ylabel="y (mm)", title=title, aspect="equal")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    for i, sub in enumerate(_axis_panels(fig)):
        sub.plot(t, ref[:, i], "k-", lw=1.2)
        sub.plot(t, tip[:, i], color=color, lw=1.0)
    fig.tight_layout()
    return _png(fig)


def uncertainty_png(record: RunRecord, kind: str, title: str) -> bytes:
    """Actual tip, BNN-predicted tip and its ±1σ_P band (x-y plane and per axis)."""
    t = record.column("t")
    ref, tip = _xyz(record, "reference"), _xyz(record, "tip_true")
    pred, sigma = _xyz(record, "pred_tip"), _xyz(record, "pred_sigma")
    color = COLOR.get(kind, "tab:red")
    fig = plt.figure(figsize=(11, 5))
    ax = fig.add_subplot(1, 2, 1)
    radius = np.linalg.norm(sigma[:, :2], axis=1)
    discs = [Circle((x, y), r) for x, y, r in zip(pred[:, 0], pred[:, 1], radius, strict=True)]
    ax.add_collection(PatchCollection(discs, facecolor=color, edgecolor="none", alpha=0.15))
    ax.plot(ref[:, 0], ref[:, 1], "k-", lw=1.2, label="desired")
    ax.plot(tip[:, 0], tip[:, 1], color=color, lw=1.2, label="actual")
    ax.plot(pred[:, 0], pred[:, 1], "--", color=color, lw=1.0, label="BNN prediction P̃(θ)")
    ax.set(xlabel="x (mm)", ylabel="y (mm)", aspect="equal",
           title=f"{title}: mean ‖σ_P‖ {_mean_text(np.linalg.norm(sigma, axis=1))}")
    ax.autoscale_view()
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    for i, sub in enumerate(_axis_panels(fig)):
        sub.fill_between(t, pred[:, i] - sigma[:, i], pred[:, i] + sigma[:, i], color=color,
                         alpha=0.25, lw=0, label="±1σ_P")
        sub.plot(t, ref[:, i], "k-", lw=1.0)
        sub.plot(t, tip[:, i], color=color, lw=1.0)
        sub.plot(t, pred[:, i], "--", color=color, lw=0.9)
    fig.tight_layout()
    return _png(fig)
