"""Saving figures: the format from the file's suffix, written atomically, the same bytes every time.

Headless: figures are :class:`matplotlib.figure.Figure` objects on an Agg
canvas, never pyplot, so drawing changes no global backend or state a
caller's own pyplot session depends on.
"""

from __future__ import annotations

from pathlib import Path

from ..errors import InputError
from ..io import atomic_output

FORMATS = {".png": "png", ".svg": "svg", ".pdf": "pdf"}


def figure_format(out_path) -> str:
    """The output format from the file name's suffix (.png, .svg or .pdf)."""
    suffix = Path(out_path).suffix.lower()
    fmt = FORMATS.get(suffix)
    if fmt is None:
        got = f"'{suffix}'" if suffix else "no suffix"
        raise InputError(f"cannot tell the figure format from {got}: name it .png or .svg (or .pdf)", out_path)
    return fmt


def save_figure(fig, out_path, force: bool = True) -> Path:
    """Write a figure atomically; the format follows the suffix. SVG and PDF carry no date, so bytes repeat."""
    import matplotlib

    fmt = figure_format(out_path)
    meta = {"Date": None} if fmt in ("svg", "pdf") else None
    with matplotlib.rc_context({"svg.hashsalt": "pipeloc"}), atomic_output(out_path, force) as f:
        fig.savefig(f, format=fmt, dpi=150, metadata=meta)
    return Path(out_path)
