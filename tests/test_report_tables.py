"""The Table writer: exact CSV, Markdown layout, LaTeX escaping, None cells, stable bytes."""

from __future__ import annotations

import csv
import io

from rich.console import Console

from himpc_cli.report.tables import Table

AWKWARD = [0.1 + 0.2, 1.0 / 3.0, 1e-300, -2.5e17, 123456.789012345678, 5e-324]


def make_table() -> Table:
    return Table(
        "RMSE (mm) of p_x at 5% noise",
        ["", "x", "y", "z"],
        rows=[["Train set", 1.23456, 0.5, None], ["±1σ coverage", 0.6827, 1.0, 0.0]],
        note="RMSE in mm",
    )


def test_csv_round_trip_is_exact():
    table = Table(
        "t",
        ["", "a", "b", "c", "d", "e", "f"],
        rows=[
            ["floats", *AWKWARD],
            ["mixed", 3, None, "text, with comma", -0.0, float("inf"), 2.0],
        ],
    )
    text = table.to_csv()
    rows = list(csv.reader(io.StringIO(text)))
    assert rows[0] == ["", "a", "b", "c", "d", "e", "f"]
    assert [float(v) for v in rows[1][1:]] == AWKWARD  # repr: no digit lost
    assert rows[1][1:] == [repr(v) for v in AWKWARD]
    assert rows[2] == ["mixed", "3", "", "text, with comma", "-0.0", "inf", "2.0"]
    assert text.endswith("\n") and "\r" not in text
    assert len(text.splitlines()) == 3


def test_csv_ignores_display_digits():
    table = Table("t", ["", "v"], rows=[["r", 1.0 / 7.0]], digits=1)
    assert table.to_csv().splitlines()[1] == f"r,{1.0 / 7.0!r}"
    assert table.text_rows() == [["r", "0.1"]]


def test_markdown_layout():
    assert make_table().to_markdown() == (
        "**RMSE (mm) of p_x at 5% noise**\n"
        "\n"
        "|  | x | y | z |\n"
        "|---|---:|---:|---:|\n"
        "| Train set | 1.235 | 0.500 | – |\n"
        "| ±1σ coverage | 0.683 | 1.000 | 0.000 |\n"
        "\n"
        "RMSE in mm\n"
    )


def test_markdown_without_note_has_no_trailing_blank_line():
    md = Table("T", ["", "v"], rows=[["r", 2.0]]).to_markdown()
    assert md == "**T**\n\n|  | v |\n|---|---:|\n| r | 2.000 |\n"


def test_latex_escaping_and_layout():
    tex = make_table().to_latex()
    assert tex == (
        "\\begin{table}[t]\n"
        "\\centering\n"
        "\\caption{RMSE (mm) of p\\_x at 5\\% noise}\n"
        "\\begin{tabular}{lrrr}\n"
        "\\hline\n"
        " & x & y & z \\\\\n"
        "\\hline\n"
        "Train set & 1.235 & 0.500 & -- \\\\\n"
        "$\\pm$1$\\sigma$ coverage & 0.683 & 1.000 & 0.000 \\\\\n"
        "\\hline\n"
        "\\end{tabular}\n"
        "\\end{table}\n"
    )
    for raw in ("σ", "±", "–"):
        assert raw not in tex


def test_latex_escapes_every_special_character_once():
    table = Table("a_b & c # d % e \\ f", ["", "col_1"], rows=[["100% & #2", "σ_τ"]])
    tex = table.to_latex()
    assert r"\caption{a\_b \& c \# d \% e \textbackslash{} f}" in tex
    assert r" & col\_1 \\" in tex
    assert r"100\% \& \#2 & $\sigma$\_τ \\" in tex
    assert r"\\_" not in tex and r"\%%" not in tex


def test_none_cells_render_as_en_dash_everywhere():
    table = Table("t", ["", "v"], rows=[["r", None]])
    assert table.cell(None) == "–"
    assert "| r | – |" in table.to_markdown()
    assert "r & -- \\\\" in table.to_latex()  # LaTeX's en dash
    assert table.to_csv().splitlines()[1] == "r,"  # empty in the data file
    console = Console(record=True, width=60, color_system=None)
    console.print(table.to_rich())
    assert "–" in console.export_text()


def test_rich_table_has_title_header_and_cells():
    console = Console(record=True, width=100, color_system=None)
    console.print(make_table().to_rich())
    text = console.export_text()
    for part in (
        "RMSE (mm) of p_x at 5% noise",
        "Train set",
        "1.235",
        "±1σ coverage",
        "RMSE in mm",
    ):
        assert part in text


def test_output_is_byte_stable(tmp_path):
    first, second = make_table().files("table_I_kinematic"), make_table().files("table_I_kinematic")
    assert sorted(first) == [
        "table_I_kinematic.csv",
        "table_I_kinematic.md",
        "table_I_kinematic.tex",
    ]
    assert first == second
    table = make_table()
    assert table.files("s") == table.files("s")
    table.write(tmp_path, "table_I_kinematic")
    for name, data in first.items():
        assert (tmp_path / name).read_bytes() == data
    assert first["table_I_kinematic.md"].decode("utf-8").count("–") == 1


def test_pipes_and_brackets_in_cells_survive_every_format():
    table = Table("σ/|e| [mm]", ["", "median |error| [mm]"], [["|e| > 2σ", 1.5]])
    md = table.to_markdown()
    assert "| median \\|error\\| [mm] |" in md and "| \\|e\\| > 2σ | 1.500 |" in md
    assert all(line.count("|") - line.count("\\|") == 3 for line in md.splitlines()[2:])
    assert "$|$e$|$ > 2$\\sigma$" in table.to_latex()
    console = Console(width=80, record=True)
    console.print(table.to_rich())
    text = console.export_text()
    assert "[mm]" in text and "|error|" in text  # not eaten as rich markup
