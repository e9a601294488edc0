"""Matplotlib figures as reproducible bytes: a 300 dpi PNG and a PDF of each figure.

Matplotlib is imported on first use (``pyplot``), not with this module, so that a stage
that imports its figure code starts (e.g. reaches a track run's first control step)
without paying for it."""

from __future__ import annotations

import io
from types import ModuleType
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    import matplotlib.pyplot as plt


def pyplot() -> ModuleType:
    """``matplotlib.pyplot`` on the non-interactive Agg backend (imported on first call)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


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
        pyplot().close(fig)
