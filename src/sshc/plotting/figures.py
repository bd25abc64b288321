"""The reproduction's figures: Fig. 5 (three controllers side by side) and the frontier.

Both functions build a figure at its printed size (:mod:`sshc.plotting.style`) from results
already computed and return it; saving is the caller's job. The Agg canvas is used directly,
so no display or pyplot state is involved.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
from matplotlib.artist import Artist
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Patch
from matplotlib.transforms import Bbox

from sshc.plotting.style import DOUBLE_COLUMN, PALETTE, SINGLE_COLUMN, paper_figure, paper_style
from sshc.scenarios import paper
from sshc.scenarios.simulate import Trajectory

__all__ = ["fig5_figure", "frontier_figure"]

FINGER_COLOURS = {"middle": PALETTE[2], "index": PALETTE[1], "thumb": PALETTE[0]}
TITLES = {
    "sshc": "SSHC",
    "sshc_adaptive": "SSHC, adaptive $Q_p$",
    "integrator": "Integrator (Eq. 2)",
    "inverse_feedback": "Inverse feedback (Eq. 3)",
}


def _overlap(box: Bbox, others: list[Bbox]) -> float:
    """Total area of ``box`` shared with ``others``, display units squared."""
    total = 0.0
    for other in others:
        w = min(box.x1, other.x1) - max(box.x0, other.x0)
        h = min(box.y1, other.y1) - max(box.y0, other.y0)
        total += max(w, 0.0) * max(h, 0.0)
    return total


def _place_labels(fig: Figure, ax: Axes, points: list[tuple[float, float, str, str]]) -> None:
    """Annotate each ``(x, y, text, colour)`` at the offset around its point whose box overlaps the
    labels already placed and the markers least and stays inside the axes (greedy, nearest offsets
    first; a free one ends the search). The layout is frozen first, so the points stay put."""
    fig.canvas.draw()
    fig.set_layout_engine("none")
    renderer = fig.canvas.get_renderer()  # type: ignore[attr-defined]
    pad = 3.0 * fig.dpi / 72.0
    taken = [
        Bbox.from_extents(mx - pad, my - pad, mx + pad, my + pad)
        for mx, my in (ax.transData.transform((x, y)) for x, y, _, _ in points)
    ]
    directions = ((1, 0.5), (1, -1.5), (-1, 0.5), (-1, -1.5), (0, 1.2), (0, -2.2), (1, 1.5), (-1, 1.5))
    offsets = [(r * dx, r * dy) for r in (4.0, 10.0) for dx, dy in directions]
    for x, y, text, colour in points:
        best: tuple[float, float, float] | None = None
        for dx, dy in offsets:
            label = ax.annotate(
                text,
                (x, y),
                xytext=(dx, dy),
                textcoords="offset points",
                ha="left" if dx > 0 else "right" if dx < 0 else "center",
                color=colour,
            )
            box = label.get_window_extent(renderer)
            inside = _overlap(box, [ax.bbox])
            cost = _overlap(box, taken) + 10.0 * (box.width * box.height - inside)
            label.remove()
            if best is None or cost < best[0]:
                best = (cost, dx, dy)
            if cost == 0.0:
                break
        assert best is not None
        _, dx, dy = best
        label = ax.annotate(
            text,
            (x, y),
            xytext=(dx, dy),
            textcoords="offset points",
            ha="left" if dx > 0 else "right" if dx < 0 else "center",
            color=colour,
        )
        taken.append(label.get_window_extent(renderer))


@paper_style
def fig5_figure(trajectories: Mapping[str, Trajectory], noise_sd: float) -> Figure:
    """Finger positions against their object limits, and the two command velocities, 0-12 s.

    One column per controller (``trajectories`` maps controller name to its fig5 run); two-column
    print width.
    """
    fig = paper_figure(DOUBLE_COLUMN, 4.0)
    axes = fig.subplots(
        2, len(trajectories), sharex=True, sharey="row", height_ratios=(3, 1.4), squeeze=False
    )
    for col, (name, traj) in enumerate(trajectories.items()):
        top, bottom = axes[0, col], axes[1, col]
        for span in (paper.PINCH_HOLD, paper.FULL_HOLD):
            top.axvspan(*span, color="0.9", lw=0)
        for end in paper.TRIAL_ENDS[:-1]:
            for ax in (top, bottom):
                ax.axvline(end, color="0.6", lw=0.6, ls=":")
        for i, (_finger, colour) in enumerate(FINGER_COLOURS.items()):
            top.plot(traj.time, traj.actual[:, i], color=colour, lw=1.2)
            top.plot(traj.time, traj.joint_command[:, i], color=colour, lw=0.6, alpha=0.7, ls="--")
            top.axhline(paper.OBJECT_LIMITS[i], color=colour, lw=0.7, ls=":")
        top.set_title(TITLES.get(name, name))
        top.set_ylim(-1.05, 1.22)
        bottom.plot(traj.time, traj.commands[:, 0], color="k", lw=1.0)
        bottom.plot(traj.time, traj.commands[:, 1], color="0.55", lw=1.0)
        bottom.set_xlabel("time (s)")
        top.text(float(np.mean(paper.PINCH_HOLD)), 1.08, "pinch", ha="center", va="bottom", color="0.35")
        top.text(float(np.mean(paper.FULL_HOLD)), 1.08, "full", ha="center", va="bottom", color="0.35")
    axes[0, 0].set_ylabel("finger position (normalised)")
    axes[1, 0].set_ylabel("command (units/s)")
    handles: list[Artist] = [Line2D([], [], color=c, lw=1.2, label=f) for f, c in FINGER_COLOURS.items()]
    handles += [
        Line2D([], [], color="0.3", lw=0.6, ls="--", label="joint command"),
        Line2D([], [], color="0.3", lw=0.7, ls=":", label="object limit"),
        Line2D([], [], color="k", lw=1.0, label=r"$v_{c1}$ (close all)"),
        Line2D([], [], color="0.55", lw=1.0, label=r"$v_{c2}$ (middle)"),
        Patch(color="0.9", label="hold window"),
    ]
    fig.legend(handles=handles, loc="outside lower center", ncols=4, frameon=False)
    fig.suptitle(f"Slot-object grasps (cf. Fig. 5); feedback noise sd {noise_sd:.3g}")
    return fig


@paper_style
def frontier_figure(frontier: Mapping[str, Mapping[str, object]], noise_sd: float) -> Figure:
    """``drift_rms`` (hold under noise) against ``retained_fraction`` (push along the manifold),
    one-column print width; each point labelled with its knob, placed where labels do not collide."""
    fig = paper_figure(SINGLE_COLUMN, 3.3)
    ax = fig.subplots()
    styles = {
        "sshc": ("o-", PALETTE[0]),
        "sshc_adaptive": ("^-", PALETTE[2]),
        "inverse_feedback": ("s--", PALETTE[1]),
    }
    formats = {"threshold": "{:g} nats", "q_p_scale": "{:g}", "cutoff_hz": "{:g} Hz"}
    points: list[tuple[float, float, str, str]] = []
    for name, (marker, colour) in styles.items():
        if name not in frontier:
            continue
        data = frontier[name]
        knob = next(k for k in formats if k in data)  # the curve's own knob
        fmt = formats[knob]
        x = np.asarray(data["retained_fraction"], dtype=float)
        y = np.asarray(data["drift_rms"], dtype=float)
        ax.plot(x, y, marker, color=colour, ms=3.5, label=TITLES[name])
        points += [
            (float(xi), float(yi), fmt.format(k), colour)
            for xi, yi, k in zip(x, y, data[knob], strict=True)  # type: ignore[call-overload]
        ]
    ax.set_xlabel("retained fraction of a push along the manifold")
    ax.set_ylabel("drift RMS under noise (normalised)")
    ax.set_yscale("symlog", linthresh=1e-3)  # the rest model drifts two decades under inverse feedback
    ax.set_title(f"Compliance against drift (noise sd {noise_sd:.3g})")
    ax.grid(alpha=0.3, lw=0.5)
    ax.margins(0.12)
    fig.legend(
        loc="outside lower center",
        ncols=2,
        frameon=False,
        title="labels: push-test threshold, $Q_p$ scale or cutoff",
    )
    _place_labels(fig, ax, points)
    return fig
