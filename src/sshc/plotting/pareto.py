"""The Pareto figure of a sweep or a tuning: every settings point on two measures, the front drawn."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from matplotlib.figure import Figure

from sshc.plotting.style import PALETTE, SINGLE_COLUMN, paper_figure, paper_style

__all__ = ["pareto_figure"]


@paper_style
def pareto_figure(
    x: Sequence[float],
    y: Sequence[float],
    front: Sequence[int],
    *,
    xlabel: str,
    ylabel: str,
    feasible: Sequence[bool] | None = None,
    default: int | None = None,
    chosen: int | None = None,
    title: str = "",
    front_label: str = "Pareto front",
) -> Figure:
    """Points ``(x[i], y[i])``; those in ``front`` joined by a staircase in order of ``x`` (the
    front of these two measures, both to be minimised); points that break a constraint hollow;
    ``default`` and ``chosen`` marked. Infinite values are left out (counted in the legend)."""
    xs, ys = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
    ok = np.ones(xs.shape, dtype=bool) if feasible is None else np.asarray(feasible, dtype=bool)
    finite = np.isfinite(xs) & np.isfinite(ys)
    fig = paper_figure(SINGLE_COLUMN, 3.2)
    ax = fig.add_subplot()
    shown = finite & ok
    ax.scatter(xs[shown], ys[shown], s=9, color=PALETTE[5], label="settings point", linewidths=0)
    hollow = finite & ~ok
    if hollow.any():
        ax.scatter(
            xs[hollow],
            ys[hollow],
            s=9,
            facecolors="none",
            edgecolors=PALETTE[6],
            linewidths=0.5,
            alpha=0.5,
            label="breaks a constraint",
        )
    on_front = [i for i in front if finite[i]]
    if on_front:
        order = sorted(on_front, key=lambda i: (xs[i], ys[i]))
        ax.plot(xs[order], ys[order], "o", color=PALETTE[0], ms=3.5, label=front_label)
        ax.step(xs[order], ys[order], where="post", color=PALETTE[0], lw=0.8)
    for index, colour, label, marker in (
        (default, PALETTE[1], "default", "s"),
        (chosen, PALETTE[2], "chosen", "*"),
    ):
        if index is not None and finite[index]:
            ax.scatter(
                [xs[index]],
                [ys[index]],
                s=45 if marker == "*" else 22,
                marker=marker,
                color=colour,
                label=label,
                zorder=5,
            )
    missing = int((~finite).sum())
    if missing:
        ax.plot([], [], " ", label=f"{missing} off the plot (an event never happened)")
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    if title:
        ax.set_title(title)
    fig.legend(frameon=False, loc="outside lower center", ncol=2)
    return fig
