"""Publication figures from HAND-MADE series and records: every figure as a PDF beside a
300 dpi PNG (byte-stable), Fig. 4 with a legend and its own y-range on every panel of each
controller, and the positioning before the tracking drawn apart ("approach") in Fig. 3,
Fig. 7 and a run's path figure."""

from __future__ import annotations

from typing import Any

import matplotlib.pyplot as plt
import numpy as np
import pytest
from figure_checks import png_dpi
from test_comparison_tables import make_run

from himpc_cli.comparison import figures as cmp_figures
from himpc_cli.comparison.gather import RunInfo
from himpc_cli.comparison.report import report_markdown
from himpc_cli.comparison.runlog import TrackSeries
from himpc_cli.report.png import figure_files
from himpc_cli.tracking.figures import band_limits, path_figure
from himpc_cli.tracking.loop import RunRecord

DT = 0.1


def circle(n: int, radius: float, z: float = 0.05) -> np.ndarray:
    a = np.linspace(0.0, 2 * np.pi, n)
    return np.column_stack([radius * np.cos(a), radius * np.sin(a), np.full(n, z)])


def series(
    n: int = 60,
    sigma: float = 0.001,
    lag: float = 0.0002,
    n_approach: int = 5,
    start: np.ndarray | None = None,
) -> TrackSeries:
    """A circle tracked with a small lag; the tip starts at ``start`` (home) and reaches
    the path over the first tracking steps; ``n_approach`` approach steps before it."""
    ref = circle(n, 0.005)
    tip = ref + lag
    if start is not None:
        blend = np.clip(np.arange(n) / 10.0, 0.0, 1.0)[:, None]
        tip = (1 - blend) * start + blend * tip
    home = np.array([0.0, 0.0, 0.06])
    approach = home + np.linspace(0.0, 1.0, n_approach)[:, None] * (ref[0] - home)
    return TrackSeries(
        t=np.arange(n) * DT,
        reference=ref,
        tip=tip,
        error=tip - ref,
        pred_tip=tip + 0.0001,
        pred_sigma=np.full((n, 3), sigma),
        theta=np.zeros((n, 5)),
        approach_t=(np.arange(n_approach) - n_approach) * DT,
        approach_tip=approach,
        approach_error=approach - ref[0],
    )


@pytest.fixture
def logs(monkeypatch: pytest.MonkeyPatch) -> dict[str, TrackSeries]:
    """Run id -> the series its log reads as (the comparison figures read no file)."""
    by_run: dict[str, TrackSeries] = {}
    monkeypatch.setattr(
        cmp_figures, "read_artifact_file", lambda folder, name, manifest: folder.name.encode()
    )
    monkeypatch.setattr(cmp_figures, "read_track_series", lambda data: by_run[data.decode()])
    return by_run


def run(
    run_id: str,
    controller: str,
    role: str,
    s: TrackSeries,
    by_run: dict[str, Any],
    first_step: int = 0,
) -> RunInfo:
    info = make_run(run_id, controller, role, error_window={"first_step": first_step})
    info.folder = info.folder.with_name(run_id)
    by_run[run_id] = s
    return info


def line_labels(ax: plt.Axes) -> list[str]:
    return [line.get_label() for line in ax.get_lines()]


# ----------------------------------------------------------------------- files
def test_every_figure_is_a_pdf_beside_a_300_dpi_png() -> None:
    def make() -> plt.Figure:
        fig, ax = plt.subplots(figsize=(4, 3))
        ax.plot([0, 1], [0, 1], label="a")
        ax.scatter(np.arange(500), np.arange(500), s=2, rasterized=True)
        return fig

    files = figure_files("fig", make())
    assert sorted(files) == ["fig.pdf", "fig.png"]
    assert files["fig.pdf"].startswith(b"%PDF-")
    assert round(png_dpi(files["fig.png"])) == 300
    # 4 x 3 inches at 300 dpi
    width, height = np.frombuffer(files["fig.png"][16:24], ">u4")
    assert (width, height) == (1200, 900)
    # no date or software version: a rerun writes the same bytes
    assert figure_files("fig", make()) == files
    assert b"CreationDate" not in files["fig.pdf"]
    assert figure_files("none", None) == {}


def test_report_links_the_pdf_beside_each_png() -> None:
    md = report_markdown("t", [], [], ["fig3_paths.png", "fig7_errors_square.png"])
    assert "![" in md and "(fig3_paths.png)" in md
    assert "[fig3_paths.pdf](fig3_paths.pdf)" in md
    assert "[fig7_errors_square.pdf](fig7_errors_square.pdf)" in md


# ----------------------------------------------------------------------- Fig. 4
def test_fig4_each_controller_has_its_own_range_and_every_panel_a_legend(
    logs: dict[str, TrackSeries],
) -> None:
    # MPC 1's band is ±50 mm, Hi-MPC's ±0.1 mm around a 10 mm circle
    runs = [
        run("run-p", "primary", "circle10", series(sigma=0.05), logs),
        run("run-h", "himpc", "circle10", series(sigma=0.0001), logs),
    ]
    fig = cmp_figures.fig4_figure(runs)
    assert fig is not None
    axes = fig.get_axes()
    assert len(axes) == 1 + 2 * 3  # x-y plane, then x, y, z per controller
    for ax in axes:
        assert ax.get_legend() is not None, ax.get_title() or ax.get_ylabel()
    time_panels = axes[1:]
    assert [ax.get_title() for ax in time_panels[::3]] == ["MPC 1", "Hi-MPC"]
    himpc_x = time_panels[3]
    low, high = himpc_x.get_ylim()
    # Hi-MPC's x panel spans its ~10 mm of motion, not MPC 1's band (±50 mm)
    assert 10.0 < high - low < 13.0
    mpc1_x = time_panels[0]
    labels = [t.get_text() for t in mpc1_x.get_legend().get_texts()]
    assert "±1σ_P (cut at the axis)" in labels and "desired" in labels
    # MPC 1's panel shows its traces (~10 mm), the band (±50 mm) cut one span beyond them
    assert 30.0 < mpc1_x.get_ylim()[1] - mpc1_x.get_ylim()[0] < 35.0
    assert "±1σ_P" in [t.get_text() for t in himpc_x.get_legend().get_texts()]
    plt.close(fig)


def test_fig4_plane_is_set_by_the_path_not_a_far_prediction(logs: dict[str, TrackSeries]) -> None:
    far = series(sigma=0.05)
    far.pred_tip = far.tip + np.array([0.08, 0.0, 0.0])  # MPC 1's BNN 80 mm off
    runs = [
        run("run-p", "primary", "circle10", far, logs),
        run("run-h", "himpc", "circle10", series(sigma=0.0001), logs),
    ]
    fig = cmp_figures.fig4_figure(runs)
    plane = fig.get_axes()[0]
    fig.canvas.draw()
    low, high = plane.get_xlim()
    assert high - low < 40.0  # the 10 mm circle, not out to the prediction at +80 mm
    plt.close(fig)


def test_band_limits() -> None:
    lines = (np.array([0.0, 10.0]),)
    # a narrow band: everything shown, not cut
    limits, cut = band_limits(lines, np.array([-0.5, 9.5]), np.array([0.5, 10.5]))
    assert not cut and limits[0] < -0.5 and limits[1] > 10.5
    # a wide band: cut one span (10 mm) beyond the traces
    limits, cut = band_limits(lines, np.array([-50.0, -40.0]), np.array([50.0, 60.0]))
    assert cut and limits == pytest.approx((-10.5, 20.5))
    assert band_limits((np.array([np.nan]),), np.zeros(1), np.zeros(1)) == (None, False)


# ----------------------------------------------------------------------- approach
def test_series_split_at_the_error_window() -> None:
    s = series(n=20, n_approach=4)
    t, tip, err = s.lead_in(6)
    # approach steps, then tracking steps 0..6 (joined to the tracking trace)
    assert len(t) == 4 + 7 and t[0] < 0 and t[-1] == pytest.approx(0.6)
    np.testing.assert_array_equal(tip[-1], s.tip[6])
    assert len(err) == len(t)
    tracked = s.tracking(6)
    assert len(tracked.t) == 14 and tracked.t[0] == pytest.approx(0.6)
    # no approach and the window from step 0: nothing to draw apart
    bare = series(n=20, n_approach=0)
    assert len(bare.lead_in(0)[0]) == 0
    assert len(bare.tracking(0).t) == 20


def test_fig3_and_fig7_draw_the_approach_apart(logs: dict[str, TrackSeries]) -> None:
    home = np.array([0.0, 0.0, 0.06])
    runs = [
        run("run-c-p", "primary", "circle", series(), logs),
        run("run-s-h", "himpc", "square", series(start=home, n_approach=0), logs, first_step=10),
        run("run-s-pi", "pinv", "square", series(start=home, n_approach=0), logs, first_step=10),
    ]
    fig3 = cmp_figures.fig3_figure(runs)
    circle_ax, square_ax = fig3.get_axes()
    for ax in (circle_ax, square_ax):
        labels = line_labels(ax)
        assert labels.count("approach") == 1, labels
        approach = ax.get_lines()[labels.index("approach")]
        assert approach.get_linestyle() == "--" and approach.get_linewidth() < 1.0
    # the square's tracking trace starts at the error window, not at home
    hi = square_ax.get_lines()[line_labels(square_ax).index("Hi-MPC")]
    assert len(hi.get_xdata()) == 60 - 10
    assert hi.get_xdata()[0] == pytest.approx(series(start=home).tip[10, 0] * 1e3)
    plt.close(fig3)

    fig7 = cmp_figures.fig7_figure(runs, "square")
    *errors, path = fig7.get_axes()
    assert "approach" in line_labels(path)
    for ax in errors:
        labels = line_labels(ax)
        assert "approach" in labels
        # the approach's large errors do not set the error panels' range
        tracked = max(
            np.max(line.get_ydata()) for line in ax.get_lines() if line.get_label() != "approach"
        )
        fig7.canvas.draw()
        assert ax.get_ylim()[1] < 1.1 * tracked
    plt.close(fig7)


def test_run_path_figure_draws_the_approach_apart() -> None:
    s = series(n=30, n_approach=4, start=np.array([0.0, 0.0, 0.06]))
    steps = [
        {"phase": "approach", "t": t, "reference": s.reference[0], "tip_true": tip}
        for t, tip in zip(s.approach_t, s.approach_tip, strict=True)
    ]
    steps += [
        {"phase": "track", "t": t, "reference": r, "tip_true": tip}
        for t, r, tip in zip(s.t, s.reference, s.tip, strict=True)
    ]
    record = RunRecord(duration=3.0, dt=DT, steps=steps)
    fig = path_figure(record, "himpc", "title", first=10)
    xy, *time_panels = fig.get_axes()
    labels = line_labels(xy)
    assert labels.count("approach") == 1
    approach = xy.get_lines()[labels.index("approach")]
    assert len(approach.get_xdata()) == 4 + 11  # approach steps, tracking steps 0..10
    actual = xy.get_lines()[labels.index("actual (himpc)")]
    assert len(actual.get_xdata()) == 30 - 10
    for ax in time_panels:
        assert any(line.get_linestyle() == "--" for line in ax.get_lines())
    files = figure_files("path", fig)
    assert files["path.pdf"].startswith(b"%PDF-") and round(png_dpi(files["path.png"])) == 300
