"""Comparison figures from run logs, in the style of the paper's Figs. 3, 4 and 7, as
matplotlib figures (``report.png.figure_files`` writes them as PNG and PDF).

* ``fig3_figure``: desired path (black) and actual tip, MPC 1 (blue) vs Hi-MPC (green; a
  feedback variant such as ``himpc+tip``: olive, never drawn as Hi-MPC), one
  x-y panel per path (circle, square);
* ``fig4_figure``: the 10 mm circle from home: actual tip (full), BNN-predicted tip
  (dashed) and the ±1σ_P band, MPC 1 vs Hi-MPC, in x-y and per axis over time, one column
  of axis panels per controller with its own y-range (a band far wider than the traces
  is cut at the axis and says so in its legend entry; in x-y, a prediction far off the
  path is cut at the axis likewise);
* ``fig7_figure``: |e| over time per axis and the x-y path, Hi-MPC (green) vs the
  pseudo-inverse controller (red).

The positioning before the error window (the approach of an ``on_path`` path, and for a
path started from home the tracking steps before its error window starts) is drawn apart
from the tracking, as a thin grey dashed line labelled "approach" (``APPROACH_STYLE``);
positions in mm, times in s.
"""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from himpc_cli.comparison.gather import ROLE_LABELS, RunInfo, controller_label  # noqa: E402
from himpc_cli.comparison.runlog import TrackSeries, read_track_series  # noqa: E402
from himpc_cli.store.artifacts import read_artifact_file  # noqa: E402
from himpc_cli.tracking.figures import APPROACH_STYLE, band_limits  # noqa: E402

MM = 1e3
AXES = ("x", "y", "z")
COLOR = {
    "himpc": "tab:green",
    "primary": "tab:blue",
    "pinv": "tab:red",
    "himpc+tip": "tab:olive",
    "primary+tip": "tab:cyan",
}
"""Line colour per controller key (a feedback variant has its own; others: grey)."""


def _color(key: str) -> str:
    return COLOR.get(key, "tab:gray")


def _keys(runs: list[RunInfo], kinds: tuple[str, ...]) -> list[str]:
    """The controller keys of ``kinds`` among ``runs``: plain kinds first, then variants."""
    present = {r.key for r in runs}
    return [k for k in kinds if k in present] + sorted(
        k for k in present if k.partition("+")[0] in kinds and "+" in k
    )


def _series(run: RunInfo) -> tuple[TrackSeries, TrackSeries, tuple[np.ndarray, ...]]:
    """The run's full series, its tracking part from the error window on, and the
    positioning before it (``TrackSeries.lead_in``: t, tip, error)."""
    s = read_track_series(read_artifact_file(run.folder, "log.mcap", run.manifest))
    first = int((run.metrics.get("error_window") or {}).get("first_step") or 0)
    return s, s.tracking(first), s.lead_in(first)


def _approach_xy(ax: plt.Axes, tip: np.ndarray, labelled: bool) -> bool:
    """The approach's x-y trace (mm) on ``ax``; True once a line labelled "approach" is
    on it."""
    if len(tip) < 2:
        return labelled
    ax.plot(
        tip[:, 0] * MM, tip[:, 1] * MM, **APPROACH_STYLE, label=None if labelled else "approach"
    )
    return True


def _last(runs: list[RunInfo], role: str, key: str) -> RunInfo | None:
    picked = [r for r in runs if r.role == role and r.key == key]
    return picked[-1] if picked else None


def paths_figure(
    runs: list[RunInfo], controllers: tuple[str, ...], title: str
) -> plt.Figure | None:
    """Desired (black) vs actual tip in x-y of ``controllers`` on the circle and the square
    (one panel each, the paths present); None without any such run."""
    keys = _keys(runs, controllers)
    roles = [role for role in ("circle", "square") if any(_last(runs, role, k) for k in keys)]
    if not roles:
        return None
    fig, axes = plt.subplots(1, len(roles), figsize=(5.5 * len(roles), 5), squeeze=False)
    for ax, role in zip(axes[0], roles, strict=True):
        drawn_ref = approach = False
        for controller in keys:
            run = _last(runs, role, controller)
            if run is None:
                continue
            full, s, lead = _series(run)
            if not drawn_ref:
                ax.plot(
                    full.reference[:, 0] * MM,
                    full.reference[:, 1] * MM,
                    "k-",
                    lw=1.6,
                    label="desired",
                )
                drawn_ref = True
            approach = _approach_xy(ax, lead[1], approach)
            ax.plot(
                s.tip[:, 0] * MM,
                s.tip[:, 1] * MM,
                color=_color(controller),
                lw=1.2,
                label=controller_label(controller),
            )
        ax.set(xlabel="x (mm)", ylabel="y (mm)", title=ROLE_LABELS[role], aspect="equal")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.suptitle(title)
    fig.tight_layout()
    return fig


def fig3_figure(runs: list[RunInfo]) -> plt.Figure | None:
    """Desired vs actual paths, MPC 1 vs Hi-MPC (circle and square)."""
    return paths_figure(
        runs, ("primary", "himpc"), "Fig. 3 style: desired (black) vs actual tip, MPC 1 vs Hi-MPC"
    )


def fig4_figure(runs: list[RunInfo]) -> plt.Figure | None:
    """The 10 mm circle: actual, BNN-predicted and ±1σ_P, MPC 1 vs Hi-MPC: the x-y plane
    (left) and one column of x, y, z over time per controller, each panel with its own
    y-range and a legend."""
    chosen = [(c, _last(runs, "circle10", c)) for c in _keys(runs, ("primary", "himpc"))]
    chosen = [(c, r) for c, r in chosen if r is not None]
    if not chosen:
        return None
    cols = 1 + len(chosen)
    fig = plt.figure(figsize=(5.5 + 4.2 * len(chosen), 7))
    grid = fig.add_gridspec(3, cols, width_ratios=[1.3] + [1.0] * len(chosen))
    ax = fig.add_subplot(grid[:, 0])
    approach = False
    shown: list[np.ndarray] = []  # x-y of the desired path and the actual tips
    predicted: list[np.ndarray] = []
    for n, (controller, run) in enumerate(chosen):
        full, s, lead = _series(run)
        color = _color(controller)
        label = controller_label(controller)
        tip, pred, sig, ref = s.tip * MM, s.pred_tip * MM, s.pred_sigma * MM, s.reference * MM
        if n == 0:
            ax.plot(
                full.reference[:, 0] * MM, full.reference[:, 1] * MM, "k-", lw=1.4, label="desired"
            )
        approach = _approach_xy(ax, lead[1], approach)
        ax.plot(tip[:, 0], tip[:, 1], color=color, lw=1.2, label=f"{label} actual")
        ax.plot(pred[:, 0], pred[:, 1], "--", color=color, lw=1.0, label=f"{label} BNN P̃(θ)")
        shown += [full.reference[:, :2] * MM, tip[:, :2]]
        predicted.append(pred[:, :2])
        for i in range(3):
            sub = fig.add_subplot(grid[i, n + 1])
            lo, hi = pred[:, i] - sig[:, i], pred[:, i] + sig[:, i]
            limits, cut = band_limits((ref[:, i], tip[:, i], pred[:, i]), lo, hi)
            sub.fill_between(
                s.t,
                lo,
                hi,
                color=color,
                alpha=0.25,
                lw=0,
                label="±1σ_P" + (" (cut at the axis)" if cut else ""),
            )
            sub.plot(s.t, ref[:, i], "k-", lw=1.0, label="desired")
            sub.plot(s.t, tip[:, i], color=color, lw=1.0, label="actual")
            sub.plot(s.t, pred[:, i], "--", color=color, lw=0.9, label="BNN P̃(θ)")
            if limits is not None:
                sub.set_ylim(*limits)
            sub.set_ylabel(f"{AXES[i]} (mm)")
            sub.grid(alpha=0.3)
            sub.legend(fontsize=6, loc="best")
            if i == 0:
                sub.set_title(label, fontsize=10)
            if i == 2:
                sub.set_xlabel("t (s)")
    # a prediction far off the path is cut at the axis, as the bands are
    for i, set_limits in enumerate((ax.set_xlim, ax.set_ylim)):
        pred_i = np.concatenate([p[:, i] for p in predicted])
        limits, _ = band_limits(tuple(v[:, i] for v in shown), pred_i, pred_i)
        if limits is not None:
            set_limits(*limits)
    ax.set(
        xlabel="x (mm)",
        ylabel="y (mm)",
        aspect="equal",
        title="10 mm circle from home (band: ±1σ_P)",
    )
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    fig.suptitle("Fig. 4 style: actual (full), BNN prediction (dashed), ±1σ_P (shaded)")
    fig.tight_layout()
    return fig


def fig7_figure(runs: list[RunInfo], role: str) -> plt.Figure | None:
    """|e| per axis over time and the x-y path, Hi-MPC vs pseudo-inverse on ``role``."""
    chosen = [(c, _last(runs, role, c)) for c in _keys(runs, ("himpc", "pinv"))]
    chosen = [(c, r) for c, r in chosen if r is not None]
    if not chosen:
        return None
    fig = plt.figure(figsize=(14, 4.5))
    subs = [fig.add_subplot(1, 4, i + 1) for i in range(4)]
    approach = False
    top = np.zeros(3)
    for n, (controller, run) in enumerate(chosen):
        full, s, (lead_t, lead_tip, lead_err) = _series(run)
        color = _color(controller)
        err = np.abs(s.error) * MM
        for i in range(3):
            if len(lead_t) > 1:
                subs[i].plot(
                    lead_t,
                    np.abs(lead_err[:, i]) * MM,
                    **APPROACH_STYLE,
                    label=None if approach else "approach",
                )
            subs[i].plot(s.t, err[:, i], color=color, lw=1.0, label=controller_label(controller))
            finite = err[np.isfinite(err[:, i]), i]
            top[i] = max(top[i], float(finite.max()) if finite.size else 0.0)
        if n == 0:
            subs[3].plot(
                full.reference[:, 0] * MM, full.reference[:, 1] * MM, "k-", lw=1.4, label="desired"
            )
        approach = _approach_xy(subs[3], lead_tip, approach)
        subs[3].plot(
            s.tip[:, 0] * MM,
            s.tip[:, 1] * MM,
            color=color,
            lw=1.1,
            label=controller_label(controller),
        )
    for i in range(3):
        if top[i] > 0:  # the tracking's errors set the range, not the approach's
            subs[i].set_ylim(0.0, 1.08 * top[i])
        subs[i].set(xlabel="t (s)", ylabel=f"|e_{AXES[i]}| (mm)")
        subs[i].grid(alpha=0.3)
    subs[0].legend(fontsize=8)
    subs[3].set(xlabel="x (mm)", ylabel="y (mm)", aspect="equal")
    subs[3].grid(alpha=0.3)
    subs[3].legend(fontsize=8)
    fig.suptitle(
        f"Fig. 7 style: absolute tip errors and path, Hi-MPC vs pseudo-inverse "
        f"({ROLE_LABELS[role]})"
    )
    fig.tight_layout()
    return fig
