"""Shared figure machinery: lazy matplotlib on Agg, a fixed style, reproducible atomic saving.

Every poledrone figure is built on ``matplotlib.figure.Figure`` (no pyplot state) inside
:func:`style` — matplotlib's default style plus a few fixed rcParams, so a user's
matplotlibrc changes nothing — and saved by :func:`save_figure` without dates or software
stamps (PNGs as 256-colour palette images), so the same input gives the same bytes.
"""

from __future__ import annotations

import contextlib
from pathlib import Path

from ..results.atomic import finish, make_temporary

FORMATS = ("png", "svg", "pdf")
DPI = 100
_METADATA = {
    "png": {"Software": None},
    "svg": {"Date": None},
    "pdf": {"CreationDate": None, "ModDate": None},
}
_RC = {"svg.hashsalt": "poledrone", "svg.fonttype": "path", "pdf.fonttype": 42, "figure.dpi": DPI}

class PlotError(ValueError):
    """The input cannot be plotted (missing file, unknown metric, ...): a usage problem."""


def _mpl():
    """Import matplotlib lazily, on the Agg backend; returns the Figure class."""
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib.figure import Figure

    return Figure


@contextlib.contextmanager
def style():
    """matplotlib's default style plus :data:`_RC`: a user's matplotlibrc changes nothing.

    Wrap the whole construction of a figure (axes read rcParams when created) and its saving.
    """
    _mpl()
    import matplotlib
    import matplotlib.style

    with matplotlib.style.context("default"), matplotlib.rc_context(_RC):
        yield


def new_figure(*, figsize=(8.0, 5.0)):
    """A constrained-layout Figure (call inside :func:`style`)."""
    return _mpl()(figsize=figsize, dpi=DPI, layout="constrained")


def check_format(fmt: str) -> str:
    if fmt not in FORMATS:
        raise PlotError(f"unknown figure format '{fmt}' (choose one of {', '.join(FORMATS)})")
    return fmt


def save_figure(fig, path: str | Path, *, fmt: str = "png") -> Path:
    """Save ``fig`` reproducibly (no dates, no software stamp) and atomically; returns the path."""
    check_format(fmt)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = make_temporary(path)
    try:
        with style():
            if fmt == "png":
                _save_png(fig, str(tmp))
            else:
                fig.savefig(str(tmp), format=fmt, dpi=DPI, metadata=_METADATA[fmt])
        finish(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return path


def _save_png(fig, path) -> None:
    """PNG as a 256-colour palette image: a third of the size of matplotlib's RGBA, and it
    looks the same (figures are flat colours plus antialiasing).  No text chunks."""
    import io

    from PIL import Image

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=DPI, metadata=_METADATA["png"])
    buf.seek(0)
    with Image.open(buf) as im:
        pal = im.convert("RGB").quantize(256, method=Image.Quantize.MEDIANCUT, dither=Image.Dither.NONE)
    pal.save(path, format="png", optimize=True, dpi=(DPI, DPI))


def save_figures(figures: dict, *, out_dir: str | Path, stem: str, fmt: str = "png") -> list[Path]:
    """Save ``{topic: Figure}`` as ``out_dir/<stem>_<topic>.<fmt>``, in order."""
    check_format(fmt)
    return [save_figure(fig, Path(out_dir) / f"{stem}_{topic}.{fmt}", fmt=fmt) for topic, fig in figures.items()]
