"""Matplotlib figures that leave the process's backend alone.

Figures are built on their own Agg canvas with matplotlib's object API, not through
``pyplot``: a notebook keeps its inline backend, nothing is registered with pyplot (so
nothing has to be closed), and writing a PNG needs no display.
"""

from __future__ import annotations

import io

__all__ = ["legend_beside", "line_color", "new_figure", "pdf_bytes", "png_bytes"]


def new_figure(nrows: int = 1, ncols: int = 1, *, figsize=(6, 3.6), dpi=None, squeeze=True):
    """``(figure, axes)``: a `matplotlib.figure.Figure` of `figsize` inches on an Agg
    canvas and its ``nrows x ncols`` axes (``Figure.subplots``; one `Axes` when both
    are 1 and `squeeze`)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=figsize, dpi=dpi)
    FigureCanvasAgg(fig)
    return fig, fig.subplots(nrows, ncols, squeeze=squeeze)


def png_bytes(fig, dpi: int = 110) -> bytes:
    """The figure as PNG bytes at `dpi` dots per inch, cropped to what it draws."""
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi, bbox_inches="tight")
    return buf.getvalue()


def pdf_bytes(fig) -> bytes:
    """The figure as vector PDF bytes (for a paper), cropped like `png_bytes`. The same
    figure gives the same bytes: no creation date is stored."""
    buf = io.BytesIO()
    fig.savefig(buf, format="pdf", bbox_inches="tight", metadata={"CreationDate": None})
    return buf.getvalue()


def legend_beside(ax, fontsize: float = 8) -> None:
    """The legend of `ax` to the right of the axes, so that it covers no line or band
    (`png_bytes` and `pdf_bytes` crop to what is drawn, so the image grows to hold it)."""
    ax.legend(fontsize=fontsize, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0)


def line_color(index: int):
    """RGBA colour of line `index` in matplotlib's ``tab10`` cycle (index mod 10)."""
    import matplotlib

    return matplotlib.colormaps["tab10"](index % 10)
