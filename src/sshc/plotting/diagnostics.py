"""Figures of the consistency diagnostics: windowed NIS against its chi-square bounds.

Pure functions from computed :class:`~sshc.diagnostics.consistency.NisConsistency` to matplotlib
figures; saving is the caller's job.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from matplotlib.figure import Figure

from sshc.diagnostics.consistency import NisConsistency
from sshc.plotting.style import DOUBLE_COLUMN, PALETTE, paper_figure, paper_style

__all__ = ["nis_figure"]

FLAG_SHADE = "#f4cccc"
EVENT_SHADE = "#dddddd"


@paper_style
def nis_figure(
    panels: Sequence[tuple[str, NisConsistency]],
    dt: float,
    title: str = "",
    events: Sequence[Sequence[tuple[float, float]]] | None = None,
) -> Figure:
    """One panel per ``(label, consistency)``: the window NIS over its dof with the bounds, flags shaded.

    ``events`` (one list of ``(start, end)`` s per panel) shades where the model is known to be
    wrong (an object, a push), so the flags can be seen against them.
    """
    fig = paper_figure(DOUBLE_COLUMN, 1.5 + 1.3 * len(panels))
    axes = fig.subplots(len(panels), 1, squeeze=False)[:, 0]
    for i, (ax, (label, c)) in enumerate(zip(axes, panels, strict=True)):
        t = np.arange(c.window_nis.shape[0]) * dt
        dof = np.where(c.window_dof > 0, c.window_dof, np.nan)
        spans = list(events[i]) if events is not None else []
        for j, (start, end) in enumerate(spans):
            ax.axvspan(start, end, color=EVENT_SHADE, lw=0, label="model wrong" if j == 0 else None)
        flagged = c.above | c.below
        if flagged.any():
            ax.fill_between(
                t,
                0,
                1,
                where=flagged,
                transform=ax.get_xaxis_transform(),
                color=FLAG_SHADE,
                lw=0,
                label="flagged",
            )
        ax.plot(t, c.window_nis / dof, color=PALETTE[0], lw=0.9, label="window NIS / dof")
        ax.plot(t, c.upper / dof, color=PALETTE[1], lw=0.8, ls="--", label="chi-square bounds")
        ax.plot(t, c.lower / dof, color=PALETTE[1], lw=0.8, ls="--")
        ax.set_yscale("log")
        ax.set_ylabel("NIS / dof")
        ax.set_title(f"{label}: {100 * c.fraction_inside:.1f} % of windows inside", loc="left")
        ax.legend(loc="upper right", ncols=4)
    axes[-1].set_xlabel("time (s)")
    if title:
        fig.suptitle(title)
    return fig
