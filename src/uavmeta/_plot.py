"""Matplotlib figures that leave the process's backend alone.

Figures are built on their own Agg canvas with matplotlib's object API, not through
``pyplot``: a notebook keeps its inline backend, nothing is registered with pyplot (so
nothing has to be closed), and writing a PNG needs no display.
"""

from __future__ import annotations

import io

__all__ = [
    "DEPOT_COLOR",
    "DRONE_COLORS",
    "DRONE_LINESTYLES",
    "DRONE_MARKERS",
    "drone_cycler",
    "drone_style",
    "legend_beside",
    "new_figure",
    "pdf_bytes",
    "png_bytes",
]

# Okabe & Ito's colour-blind-safe palette without its black (the depot's) and its yellow
# (too light on white), ordered so that neighbours differ in hue and in grey.
DRONE_COLORS = ("#0072B2", "#E69F00", "#009E73", "#CC79A7", "#D55E00", "#56B4E9")
"""Colour of drones 1..6 (blue, orange, bluish green, reddish purple, vermillion, sky
blue; dark and light in turn), then again."""
DRONE_LINESTYLES = ("-", "--", ":", "-.", (0, (3, 1, 1, 1, 1, 1)), (0, (1, 3)))
"""Line style paired with each of `DRONE_COLORS`: solid, dashed, dotted, dash-dot,
dash-dot-dot, sparse dots. Colours a greyscale print makes alike (orange, purple and sky
blue) keep apart by their dashes."""
DRONE_MARKERS = (None, "o", "s", "^", "D", "v", "P")
"""Marker of each round of six drones (none for drones 1..6): drones that share a colour
and a line style differ in it."""
DEPOT_COLOR = "k"
"""Colour of the depot O: in no drone's line."""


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


def legend_beside(ax, fontsize: float = 8, **kwargs) -> None:
    """The legend of `ax` to the right of the axes, so that it covers no line or band
    (`png_bytes` and `pdf_bytes` crop to what is drawn, so the image grows to hold it).
    `kwargs`: more options of `matplotlib.axes.Axes.legend` (``handlelength``...)."""
    ax.legend(
        fontsize=fontsize, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0, **kwargs
    )


def drone_cycler():
    """The `cycler.Cycler` of the drones' line properties (color, linestyle, marker):
    each `DRONE_COLORS` with its `DRONE_LINESTYLES`, the six once per `DRONE_MARKERS`,
    so that the first 6 x 7 = 42 drones all differ in line style or marker."""
    from cycler import cycler  # plain: matplotlib's own refuses a marker of None

    pairs = cycler(color=DRONE_COLORS) + cycler(linestyle=DRONE_LINESTYLES)
    return cycler(marker=DRONE_MARKERS) * pairs


def drone_style(index: int) -> dict:
    """Line properties of drone `index` (0-based), ``{"color", "linestyle", "marker"}``
    for `matplotlib.axes.Axes.plot` and `matplotlib.lines.Line2D`: entry ``index mod 42``
    of `drone_cycler` (marker None: none drawn)."""
    cycle = drone_cycler()
    return {k: v[index % len(cycle)] for k, v in cycle.by_key().items()}
