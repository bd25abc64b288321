"""One figure style for the whole package, sized for print: figures are drawn at the width a
paper prints them (one column :data:`SINGLE_COLUMN`, two columns :data:`DOUBLE_COLUMN`), so a
font size here is the printed size, never below :data:`MIN_FONT_PT`.

Use :func:`paper_figure` to make a figure and wrap the function that fills it in
:func:`paper_style` (matplotlib reads its settings when each artist is made).
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import Any, ParamSpec, TypeVar

import matplotlib as mpl
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.text import Text

__all__ = [
    "DOUBLE_COLUMN",
    "MIN_FONT_PT",
    "PALETTE",
    "RC",
    "SINGLE_COLUMN",
    "min_font_size",
    "paper_figure",
    "paper_style",
]

#: Printed width of a one-column figure, inches.
SINGLE_COLUMN = 3.5
#: Printed width of a two-column figure, inches.
DOUBLE_COLUMN = 7.0
#: The smallest font any figure uses, points at the printed size.
MIN_FONT_PT = 7.0
#: Okabe-Ito colours: distinguishable with the common colour-vision deficiencies.
PALETTE = ("#0072B2", "#D55E00", "#009E73", "#CC79A7", "#E69F00", "#56B4E9", "#000000", "#F0E442")
#: The matplotlib settings of :func:`paper_style`.
RC: dict[str, Any] = {
    "font.size": 7.0,
    "axes.titlesize": 8.0,
    "axes.labelsize": 7.0,
    "xtick.labelsize": 7.0,
    "ytick.labelsize": 7.0,
    "legend.fontsize": 7.0,
    "figure.titlesize": 8.0,
    "lines.linewidth": 1.0,
    "axes.linewidth": 0.6,
    "xtick.major.width": 0.6,
    "ytick.major.width": 0.6,
    "xtick.major.size": 2.5,
    "ytick.major.size": 2.5,
    "legend.handlelength": 1.8,
    "legend.borderaxespad": 0.3,
}

P = ParamSpec("P")
R = TypeVar("R")


def paper_style(func: Callable[P, R]) -> Callable[P, R]:
    """Run ``func`` with the print settings :data:`RC` in force."""

    @functools.wraps(func)
    def wrapped(*args: P.args, **kwargs: P.kwargs) -> R:
        with mpl.rc_context(RC):  # type: ignore[arg-type]
            return func(*args, **kwargs)

    return wrapped


def paper_figure(width: float, height: float) -> Figure:
    """A figure of ``width`` x ``height`` inches with the Agg canvas and constrained layout."""
    fig = Figure(figsize=(width, height), layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def min_font_size(fig: Figure) -> float:
    """The smallest font size (points) of any visible, non-empty text in ``fig`` once drawn."""
    fig.canvas.draw()
    sizes = [t.get_fontsize() for t in fig.findobj(Text) if t.get_visible() and t.get_text()]
    return float(min(sizes)) if sizes else float("inf")
