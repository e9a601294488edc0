"""A small table type written as CSV, Markdown, LaTeX and a rich terminal table.

Hand-written because pandas needs optional packages (tabulate, jinja2) for Markdown and
LaTeX; the formats are simple enough to emit directly and byte-stable across runs.
"""

from __future__ import annotations

import csv
import io
from dataclasses import dataclass, field
from pathlib import Path

from rich.markup import escape
from rich.table import Table as RichTable


@dataclass
class Table:
    """Rows of labelled numeric (or text) cells under a header."""

    title: str
    header: list[str]
    rows: list[list[str | float | None]] = field(default_factory=list)
    digits: int = 3
    """Decimals of float cells."""
    note: str = ""
    """A line printed under the table (units, provenance)."""

    def cell(self, value: str | float | None) -> str:
        if value is None:
            return "–"
        if isinstance(value, float):
            return f"{value:.{self.digits}f}"
        return str(value)

    def text_rows(self) -> list[list[str]]:
        return [[self.cell(v) for v in row] for row in self.rows]

    def to_csv(self) -> str:
        buffer = io.StringIO()
        writer = csv.writer(buffer, lineterminator="\n")
        writer.writerow(self.header)
        for row in self.rows:
            writer.writerow(
                ["" if v is None else (repr(v) if isinstance(v, float) else v) for v in row]
            )
        return buffer.getvalue()

    def to_markdown(self) -> str:
        def esc(text: str) -> str:  # a "|" inside a cell (|error|) would split it
            return text.replace("|", "\\|")

        lines = [
            f"**{self.title}**",
            "",
            "| " + " | ".join(map(esc, self.header)) + " |",
            "|" + "|".join(["---"] + ["---:"] * (len(self.header) - 1)) + "|",
        ]
        lines += ["| " + " | ".join(map(esc, row)) + " |" for row in self.text_rows()]
        if self.note:
            lines += ["", self.note]
        return "\n".join(lines) + "\n"

    def to_latex(self) -> str:
        def esc(text: str) -> str:
            for a, b in (
                ("\\", r"\textbackslash{}"),
                ("&", r"\&"),
                ("%", r"\%"),
                ("_", r"\_"),
                ("#", r"\#"),
                ("σ", r"$\sigma$"),
                ("±", r"$\pm$"),
                ("–", "--"),
                ("|", r"$|$"),
            ):
                text = text.replace(a, b)
            return text

        spec = "l" + "r" * (len(self.header) - 1)
        lines = [
            r"\begin{table}[t]",
            r"\centering",
            rf"\caption{{{esc(self.title)}}}",
            rf"\begin{{tabular}}{{{spec}}}",
            r"\hline",
            " & ".join(esc(h) for h in self.header) + r" \\",
            r"\hline",
        ]
        lines += [" & ".join(esc(c) for c in row) + r" \\" for row in self.text_rows()]
        lines += [r"\hline", r"\end{tabular}", r"\end{table}"]
        return "\n".join(lines) + "\n"

    def to_rich(self) -> RichTable:
        """The table for a rich console; text is escaped, so "[mm]" is not read as markup."""
        table = RichTable(
            title=escape(self.title), caption=escape(self.note) if self.note else None
        )
        for i, name in enumerate(self.header):
            table.add_column(escape(name), justify="left" if i == 0 else "right")
        for row in self.text_rows():
            table.add_row(*(escape(c) for c in row))
        return table

    def files(self, stem: str) -> dict[str, bytes]:
        """``{stem}.csv``, ``{stem}.md``, ``{stem}.tex`` contents."""
        return {
            f"{stem}.csv": self.to_csv().encode(),
            f"{stem}.md": self.to_markdown().encode(),
            f"{stem}.tex": self.to_latex().encode(),
        }

    def write(self, folder: Path, stem: str) -> None:
        for name, data in self.files(stem).items():
            (folder / name).write_bytes(data)
