"""The Markdown report of a comparison: provenance, every table (ours beside the paper's)
and the figures, linked relatively (the report sits beside its files)."""

from __future__ import annotations

from himpc_cli.comparison.gather import ROLE_LABELS, RunInfo
from himpc_cli.comparison.tables import TREND_NOTE, PairedTable, weights_notes
from himpc_cli.report.tables import Table

FIGURE_CAPTIONS = {
    "fig3_paths.png": "Fig. 3 style: desired path (black) and actual tip, MPC 1 (blue) vs "
    "Hi-MPC (green); the approach to the path grey dashed.",
    "fig4_uncertainty.png": "Fig. 4 style: 10 mm circle from home; actual tip (full), BNN "
    "prediction (dashed), ±1σ_P band; MPC 1 (blue) vs Hi-MPC (green), "
    "one column each with its own y-range (a band far wider than the "
    "traces is cut at the axis).",
    "fig6_paths.png": "Fig. 6 style: desired path (black) and actual tip with Hi-MPC (green), "
    "(emulated) real robot.",
}


def runs_table(runs: list[RunInfo]) -> Table:
    """Provenance: one row per run."""
    table = Table("Runs compared", ["run", "path", "control", "model", "dataset", "outcome"])
    for run in runs:
        flags = run.flags()
        fault = next((f for f in flags if f.startswith("stopped by a fault")), None)
        outcome = (
            "completed" if run.metrics.get("completed", True) else fault or "stopped at the cap"
        )
        flags = [f for f in flags if f not in ("stopped at the cap", fault)]
        table.rows.append(
            [
                run.run_id,
                f"{ROLE_LABELS[run.role]} ({run.path_label()})",
                run.label,
                run.model,
                run.dataset,
                "; ".join([outcome, *flags]),
            ]
        )
    return table


def report_markdown(
    title: str,
    runs: list[RunInfo],
    tables: list[tuple[str, PairedTable]],
    figures: list[str],
    preamble: str = "",
    note: str = TREND_NOTE,
    weights: list[str] | None = None,
) -> str:
    """The report; ``tables`` are (file stem, table), ``figures`` PNG file names (each
    shown, with a link to the PDF of the same stem beside it); ``note`` (the caveat of
    reading ours beside the paper's) heads it, stated once: a table repeats no caveat
    already stated (a table with another caveat shows it under the first such table);
    ``weights`` are its weight lines (default: against the paper's simulated circle,
    ``weights_notes``)."""
    lines = [f"# {title}", ""]
    if preamble:
        lines += [preamble.rstrip(), ""]
    lines += [
        "> " + note,
        "",
        "Every number is read from the run and evaluation artifacts listed below; each "
        "table is also stored as CSV (ours and the paper's value in separate columns) "
        "and LaTeX beside this file.",
        "",
        "## Provenance",
        "",
        runs_table(runs).to_markdown(),
    ]
    weights = weights_notes(runs) if weights is None else weights
    if weights:
        lines += ["## Controller weights", "", *[f"- {w}" for w in weights], ""]
    lines += ["## Tables", ""]
    stated = {note.strip()}
    for stem, table in tables:
        new = bool(table.caveat.strip()) and table.caveat.strip() not in stated
        stated.add(table.caveat.strip())
        lines += [
            table.display(caveat=new).to_markdown(),
            f"Files: [{stem}.csv]({stem}.csv), [{stem}.md]({stem}.md), [{stem}.tex]({stem}.tex)",
            "",
        ]
    lines += ["## Figures", ""]
    for name in figures:
        caption = FIGURE_CAPTIONS.get(name)
        if caption is None and name.startswith("fig7_"):
            role = name.removeprefix("fig7_errors_").removesuffix(".png")
            caption = (
                f"Fig. 7 style: absolute tip errors per axis and path, Hi-MPC (green) "
                f"vs pseudo-inverse (red), {ROLE_LABELS.get(role, role)}; the "
                f"approach grey dashed (its errors may leave the axis)."
            )
        pdf = name.removesuffix(".png") + ".pdf"
        lines += [
            f"![{caption or name}]({name})",
            "",
            f"*{caption or name}* (PDF: [{pdf}]({pdf}))",
            "",
        ]
    return "\n".join(lines).rstrip() + "\n"
