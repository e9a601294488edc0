"""Checks of the figure files the stages write: a PDF beside a 300 dpi PNG."""

from __future__ import annotations

import struct
from pathlib import Path

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
INCH = 0.0254


def png_dpi(data: bytes) -> float:
    """The resolution a PNG declares in its pHYs chunk [dots per inch]; AssertionError if
    it is not a PNG or declares none in metres."""
    assert data.startswith(PNG_SIGNATURE), "not a PNG"
    at = len(PNG_SIGNATURE)
    while at < len(data):
        length, kind = struct.unpack(">I4s", data[at : at + 8])
        if kind == b"pHYs":
            x, y, unit = struct.unpack(">IIB", data[at + 8 : at + 17])
            assert unit == 1 and x == y, (x, y, unit)
            return x * INCH
        if kind == b"IDAT":
            break
        at += 12 + length
    raise AssertionError("no pHYs chunk before the image data")


def assert_figure_pair(folder: Path, stem: str) -> None:
    """``stem.png`` at 300 dpi and ``stem.pdf`` (a PDF) in ``folder``."""
    png = (folder / f"{stem}.png").read_bytes()
    assert round(png_dpi(png)) == 300, stem
    pdf = (folder / f"{stem}.pdf").read_bytes()
    assert pdf.startswith(b"%PDF-") and pdf.rstrip().endswith(b"%%EOF"), stem
