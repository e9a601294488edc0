"""Matplotlib figures as reproducible bytes: a 300 dpi PNG and a PDF of each figure."""

from __future__ import annotations

import io

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

DPI = 300
"""Resolution of the PNGs (and of rasterised parts, such as dense scatters, in the PDFs)."""
FORMATS = ("png", "pdf")
"""The formats every figure is written in, in this order."""
_NO_METADATA = {
    "png": {"Software": None},
    "pdf": {"Creator": None, "Producer": None, "CreationDate": None},
}
"""Metadata left out so that reruns are byte-stable (no software version, no date)."""


def figure_bytes(fig: plt.Figure, fmt: str, dpi: int = DPI) -> bytes:
    """The figure in ``fmt`` (``png`` or ``pdf``) without software/time metadata; the
    figure stays open."""
    buffer = io.BytesIO()
    fig.savefig(buffer, format=fmt, dpi=dpi, metadata=_NO_METADATA[fmt])
    return buffer.getvalue()


def figure_files(stem: str, fig: plt.Figure | None, dpi: int = DPI) -> dict[str, bytes]:
    """``{stem.png: …, stem.pdf: …}`` of the figure (empty for None); closes it."""
    if fig is None:
        return {}
    try:
        return {f"{stem}.{fmt}": figure_bytes(fig, fmt, dpi) for fmt in FORMATS}
    finally:
        plt.close(fig)
