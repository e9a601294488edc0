"""Figures of a tracking run, as matplotlib figures (``report.png.figure_files`` writes
them as PNG and PDF).

* ``path_figure`` (paper Fig. 3 style): desired path (black) and actual true tip in the
  x-y plane, and every axis over the control time; the positioning before the error
  window (``lead_in``: the approach, then for a path started from home the tracking steps
  before the window starts) apart, as a thin grey dashed line labelled "approach".
* ``uncertainty_figure`` (paper Fig. 4 style): actual tip (full), BNN-predicted tip P̃(θ)
  at the measured θ (dashed) and the ±1σ_P band of the kinematic BNN around it, in the
  x-y plane (discs of radius ‖σ_P,xy‖, at most ``MAX_DISCS``) and per axis over time;
  tracking steps only.

Positions in mm, times in s.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from himpc_cli.report.png import pyplot
from himpc_cli.tracking.loop import RunRecord

if TYPE_CHECKING:
    import matplotlib.pyplot as plt

MM = 1e3
AXES = ("x", "y", "z")
COLOR = {"himpc": "tab:green", "primary": "tab:blue", "pinv": "tab:orange"}
APPROACH_STYLE = {"color": "0.55", "linestyle": "--", "linewidth": 0.8}
"""How the positioning before the tracking is drawn (apart from the tracking trace)."""


MAX_DISCS = 400
"""At most this many σ_P discs in the x-y plane of ``uncertainty_figure`` (evenly spaced
steps): overlapping discs look the same, and one disc per step of a long run makes the
300 dpi figure slow."""


def thin(n: int, most: int) -> np.ndarray:
    """Indices of at most ``most`` evenly spaced items of ``n``, first and last included."""
    if n <= most:
        return np.arange(n)
    return np.unique(np.linspace(0, n - 1, most).round().astype(int))


def band_limits(
    lines: tuple[np.ndarray, ...], lo: np.ndarray, hi: np.ndarray
) -> tuple[tuple[float, float] | None, bool]:
    """The y-limits of a panel of ``lines`` with the band [lo, hi] around them, and whether
    the band is cut: the band is shown up to one span of the lines (at least 1 mm) beyond
    them, so a band far wider than the traces cannot hide them. (None, False) without
    finite values."""
    values = np.concatenate([np.ravel(v) for v in lines])
    values = values[np.isfinite(values)]
    if values.size == 0:
        return None, False
    low, high = float(values.min()), float(values.max())
    span = max(high - low, 1.0)
    band_lo, band_hi = np.asarray(lo, float), np.asarray(hi, float)
    band_lo, band_hi = band_lo[np.isfinite(band_lo)], band_hi[np.isfinite(band_hi)]
    b_low = float(band_lo.min()) if band_lo.size else low
    b_high = float(band_hi.max()) if band_hi.size else high
    cut = b_low < low - span or b_high > high + span
    pad = 0.05 * span
    return (max(min(b_low, low), low - span) - pad, min(max(b_high, high), high + span) + pad), cut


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


def lead_in(record: RunRecord, first: int) -> tuple[np.ndarray, np.ndarray]:
    """(t, true tip [mm]) of the positioning before tracking step ``first`` (the start of
    the error window): the approach steps, then the tracking steps up to and including
    ``first`` (so the trace joins the tracking's); empty without either."""
    t_track, tip_track = record.column("t"), _xyz(record, "tip_true")
    t_app = record.column("t", "approach")
    tip_app = np.reshape(record.column("tip_true", "approach"), (-1, 3)) * MM
    end = min(first + 1, len(t_track)) if first > 0 or len(t_app) else 0
    return (np.concatenate([t_app, t_track[:end]]), np.concatenate([tip_app, tip_track[:end]]))


def path_figure(record: RunRecord, kind: str, title: str, first: int = 0) -> plt.Figure:
    """Desired vs actual path: x-y plane and x, y, z over time; the tracking from step
    ``first`` (the error window's start), the positioning before it drawn apart."""
    t = record.column("t")[first:]
    ref, tip = _xyz(record, "reference"), _xyz(record, "tip_true")[first:]
    lead_t, lead_tip = lead_in(record, first)
    color = COLOR.get(kind, "tab:red")
    fig = pyplot().figure(figsize=(11, 5))
    ax = fig.add_subplot(1, 2, 1)
    ax.plot(ref[:, 0], ref[:, 1], "k-", lw=1.5, label="desired")
    if len(lead_t) > 1:
        ax.plot(lead_tip[:, 0], lead_tip[:, 1], **APPROACH_STYLE, label="approach")
    ax.plot(tip[:, 0], tip[:, 1], color=color, lw=1.2, label=f"actual ({kind})")
    ax.plot(tip[:1, 0], tip[:1, 1], "o", color=color, ms=4, label="start of tracking")
    ax.set(xlabel="x (mm)", ylabel="y (mm)", title=title, aspect="equal")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    t_ref = record.column("t")
    for i, sub in enumerate(_axis_panels(fig)):
        sub.plot(t_ref, ref[:, i], "k-", lw=1.2)
        if len(lead_t) > 1:
            sub.plot(lead_t, lead_tip[:, i], **APPROACH_STYLE)
        sub.plot(t, tip[:, i], color=color, lw=1.0)
    fig.tight_layout()
    return fig


def uncertainty_figure(record: RunRecord, kind: str, title: str) -> plt.Figure:
    """Actual tip, BNN-predicted tip and its ±1σ_P band (x-y plane and per axis)."""
    from matplotlib.collections import PatchCollection
    from matplotlib.patches import Circle

    t = record.column("t")
    ref, tip = _xyz(record, "reference"), _xyz(record, "tip_true")
    pred, sigma = _xyz(record, "pred_tip"), _xyz(record, "pred_sigma")
    color = COLOR.get(kind, "tab:red")
    fig = pyplot().figure(figsize=(11, 5))
    ax = fig.add_subplot(1, 2, 1)
    radius = np.linalg.norm(sigma[:, :2], axis=1)
    some = thin(len(radius), MAX_DISCS)
    discs = [
        Circle((x, y), r)
        for x, y, r in zip(pred[some, 0], pred[some, 1], radius[some], strict=True)
    ]
    ax.add_collection(PatchCollection(discs, facecolor=color, edgecolor="none", alpha=0.15))
    ax.plot(ref[:, 0], ref[:, 1], "k-", lw=1.2, label="desired")
    ax.plot(tip[:, 0], tip[:, 1], color=color, lw=1.2, label="actual")
    ax.plot(pred[:, 0], pred[:, 1], "--", color=color, lw=1.0, label="BNN prediction P̃(θ)")
    ax.set(
        xlabel="x (mm)",
        ylabel="y (mm)",
        aspect="equal",
        title=f"{title}: mean ‖σ_P‖ {_mean_text(np.linalg.norm(sigma, axis=1))}",
    )
    ax.autoscale_view()
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    for i, sub in enumerate(_axis_panels(fig)):
        sub.fill_between(
            t,
            pred[:, i] - sigma[:, i],
            pred[:, i] + sigma[:, i],
            color=color,
            alpha=0.25,
            lw=0,
            label="±1σ_P",
        )
        sub.plot(t, ref[:, i], "k-", lw=1.0)
        sub.plot(t, tip[:, i], color=color, lw=1.0)
        sub.plot(t, pred[:, i], "--", color=color, lw=0.9)
    fig.tight_layout()
    return fig
