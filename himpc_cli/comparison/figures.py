"""Comparison figures from run logs, in the style of the paper's Figs. 3, 4 and 7.

* ``fig3_png``: desired path (black) and actual tip, MPC 1 (blue) vs Hi-MPC (green; a
  feedback variant such as ``himpc+tip``: olive, never drawn as Hi-MPC), one
  x-y panel per path (circle, square);
* ``fig4_png``: the 10 mm circle from home: actual tip (full), BNN-predicted tip
  (dashed) and the ±1σ_P band, MPC 1 vs Hi-MPC, per axis over time and in x-y;
* ``fig7_png``: |e| over time per axis and the x-y path, Hi-MPC (green) vs the
  pseudo-inverse controller (red).

Tracking steps only; positions in mm, times in s. PNGs carry no timestamp metadata.
"""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from himpc_cli.comparison.gather import ROLE_LABELS, RunInfo, controller_label  # noqa: E402
from himpc_cli.comparison.runlog import TrackSeries, read_track_series  # noqa: E402
from himpc_cli.report.png import figure_png  # noqa: E402
from himpc_cli.store.artifacts import read_artifact_file  # noqa: E402

MM = 1e3
AXES = ("x", "y", "z")
COLOR = {"himpc": "tab:green", "primary": "tab:blue", "pinv": "tab:red",
         "himpc+tip": "tab:olive", "primary+tip": "tab:cyan"}
"""Line colour per controller key (a feedback variant has its own; others: grey)."""


def _color(key: str) -> str:
    return COLOR.get(key, "tab:gray")


def _keys(runs: list[RunInfo], kinds: tuple[str, ...]) -> list[str]:
    """The controller keys of ``kinds`` among ``runs``: plain kinds first, then variants."""
    present = {r.key for r in runs}
    return ([k for k in kinds if k in present]
            + sorted(k for k in present if k.partition("+")[0] in kinds and "+" in k))


def _png(fig: plt.Figure) -> bytes:
    return figure_png(fig, dpi=100)


def _series(run: RunInfo) -> TrackSeries:
    return read_track_series(read_artifact_file(run.folder, "log.mcap", run.manifest))


def _last(runs: list[RunInfo], role: str, key: str) -> RunInfo | None:
    picked = [r for r in runs if r.role == role and r.key == key]
    return picked[-1] if picked else None


def paths_png(runs: list[RunInfo], controllers: tuple[str, ...], title: str) -> bytes | None:
    """Desired (black) vs actual tip in x-y of ``controllers`` on the circle and the square
    (one panel each, the paths present); None without any such run."""
    keys = _keys(runs, controllers)
    roles = [role for role in ("circle", "square") if any(_last(runs, role, k) for k in keys)]
    if not roles:
        return None
    fig, axes = plt.subplots(1, len(roles), figsize=(5.5 * len(roles), 5), squeeze=False)
    for ax, role in zip(axes[0], roles, strict=True):
        drawn_ref = False
        for controller in keys:
            run = _last(runs, role, controller)
            if run is None:
                continue
            s = _series(run)
            if not drawn_ref:
                ax.plot(s.reference[:, 0] * MM, s.reference[:, 1] * MM, "k-", lw=1.6,
                        label="desired")
                drawn_ref = True
            ax.plot(s.tip[:, 0] * MM, s.tip[:, 1] * MM, color=_color(controller), lw=1.2,
                    label=controller_label(controller))
        ax.set(xlabel="x (mm)", ylabel="y (mm)", title=ROLE_LABELS[role], aspect="equal")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.suptitle(title)
    fig.tight_layout()
    return _png(fig)


def fig3_png(runs: list[RunInfo]) -> bytes | None:
    """Desired vs actual paths, MPC 1 vs Hi-MPC (circle and square)."""
    return paths_png(runs, ("primary", "himpc"),
                     "Fig. 3 style: desired (black) vs actual tip, MPC 1 vs Hi-MPC")


def fig4_png(runs: list[RunInfo]) -> bytes | None:
    """The 10 mm circle: actual, BNN-predicted and ±1σ_P, MPC 1 vs Hi-MPC."""
    chosen = [(c, _last(runs, "circle10", c)) for c in _keys(runs, ("primary", "himpc"))]
    chosen = [(c, r) for c, r in chosen if r is not None]
    if not chosen:
        return None
    fig = plt.figure(figsize=(12, 6))
    ax = fig.add_subplot(1, 2, 1)
    subs = [fig.add_subplot(3, 2, 2 * i + 2) for i in range(3)]
    for n, (controller, run) in enumerate(chosen):
        s = _series(run)
        color = _color(controller)
        label = controller_label(controller)
        tip, pred, sig, ref = s.tip * MM, s.pred_tip * MM, s.pred_sigma * MM, s.reference * MM
        if n == 0:
            ax.plot(ref[:, 0], ref[:, 1], "k-", lw=1.4, label="desired")
        ax.plot(tip[:, 0], tip[:, 1], color=color, lw=1.2, label=f"{label} actual")
        ax.plot(pred[:, 0], pred[:, 1], "--", color=color, lw=1.0,
                label=f"{label} BNN P̃(θ)")
        for i, sub in enumerate(subs):
            if n == 0:
                sub.plot(s.t, ref[:, i], "k-", lw=1.0)
            sub.fill_between(s.t, pred[:, i] - sig[:, i], pred[:, i] + sig[:, i], color=color,
                             alpha=0.25, lw=0)
            sub.plot(s.t, tip[:, i], color=color, lw=1.0)
            sub.plot(s.t, pred[:, i], "--", color=color, lw=0.9)
            sub.set_ylabel(f"{AXES[i]} (mm)")
            sub.grid(alpha=0.3)
    subs[-1].set_xlabel("t (s)")
    ax.set(xlabel="x (mm)", ylabel="y (mm)", aspect="equal",
           title="10 mm circle from home (band: ±1σ_P)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    fig.suptitle("Fig. 4 style: actual (full), BNN prediction (dashed), ±1σ_P (shaded)")
    fig.tight_layout()
    return _png(fig)


def fig7_png(runs: list[RunInfo], role: str) -> bytes | None:
    """|e| per axis over time and the x-y path, Hi-MPC vs pseudo-inverse on ``role``."""
    chosen = [(c, _last(runs, role, c)) for c in _keys(runs, ("himpc", "pinv"))]
    chosen = [(c, r) for c, r in chosen if r is not None]
    if not chosen:
        return None
    fig = plt.figure(figsize=(14, 4.5))
    subs = [fig.add_subplot(1, 4, i + 1) for i in range(4)]
    for n, (controller, run) in enumerate(chosen):
        s = _series(run)
        color = _color(controller)
        err = np.abs(s.error) * MM
        for i in range(3):
            subs[i].plot(s.t, err[:, i], color=color, lw=1.0, label=controller_label(controller))
        if n == 0:
            subs[3].plot(s.reference[:, 0] * MM, s.reference[:, 1] * MM, "k-", lw=1.4,
                         label="desired")
        subs[3].plot(s.tip[:, 0] * MM, s.tip[:, 1] * MM, color=color, lw=1.1,
                     label=controller_label(controller))
    for i in range(3):
        subs[i].set(xlabel="t (s)", ylabel=f"|e_{AXES[i]}| (mm)")
        subs[i].grid(alpha=0.3)
    subs[0].legend(fontsize=8)
    subs[3].set(xlabel="x (mm)", ylabel="y (mm)", aspect="equal")
    subs[3].grid(alpha=0.3)
    subs[3].legend(fontsize=8)
    fig.suptitle(f"Fig. 7 style: absolute tip errors and path, Hi-MPC vs pseudo-inverse "
                 f"({ROLE_LABELS[role]})")
    fig.tight_layout()
    return _png(fig)
