"""The reproduction's figures: Fig. 5 (three controllers side by side) and the frontier.

Both functions build a figure from results already computed and return it; saving is the
caller's job. The Agg canvas is used directly, so no display or pyplot state is involved.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.lines import Line2D

from sshc.scenarios import paper
from sshc.scenarios.simulate import Trajectory

__all__ = ["fig5_figure", "frontier_figure"]

FINGER_COLOURS = {"middle": "#1b9e77", "index": "#d95f02", "thumb": "#7570b3"}
TITLES = {
    "sshc": "SSHC",
    "sshc_adaptive": "SSHC, adaptive $Q_p$",
    "integrator": "Integrator (Eq. 2)",
    "inverse_feedback": "Inverse feedback (Eq. 3)",
}


def _figure(width: float, height: float) -> Figure:
    fig = Figure(figsize=(width, height), layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def fig5_figure(trajectories: Mapping[str, Trajectory], noise_sd: float) -> Figure:
    """Finger positions against their object limits, and the two command velocities, 0-12 s.

    One column per controller (``trajectories`` maps controller name to its fig5 run).
    """
    fig = _figure(4.2 * len(trajectories), 5.4)
    axes = fig.subplots(
        2, len(trajectories), sharex=True, sharey="row", height_ratios=(3, 1.4), squeeze=False
    )
    for col, (name, traj) in enumerate(trajectories.items()):
        top, bottom = axes[0, col], axes[1, col]
        for span in (paper.PINCH_HOLD, paper.FULL_HOLD):
            top.axvspan(*span, color="0.92", lw=0)
        for end in paper.TRIAL_ENDS[:-1]:
            for ax in (top, bottom):
                ax.axvline(end, color="0.6", lw=0.8, ls=":")
        for i, (_finger, colour) in enumerate(FINGER_COLOURS.items()):
            top.plot(traj.time, traj.actual[:, i], color=colour, lw=1.6)
            top.plot(traj.time, traj.joint_command[:, i], color=colour, lw=0.7, alpha=0.7, ls="--")
            top.axhline(paper.OBJECT_LIMITS[i], color=colour, lw=0.9, ls=":")
        top.set_title(TITLES.get(name, name))
        top.set_ylim(-1.05, 1.18)
        bottom.plot(traj.time, traj.commands[:, 0], color="k", lw=1.2, label=r"$v_{c1}$ (close all)")
        bottom.plot(traj.time, traj.commands[:, 1], color="0.5", lw=1.2, label=r"$v_{c2}$ (middle)")
        bottom.set_xlabel("time (s)")
        top.text(3.5, 1.07, "pinch", ha="center", va="bottom", fontsize=8, color="0.4")
        top.text(9.5, 1.07, "full grasp", ha="center", va="bottom", fontsize=8, color="0.4")
    axes[0, 0].set_ylabel("finger position (normalised)")
    axes[1, 0].set_ylabel("command velocity\n(control units/s)")
    handles = [Line2D([], [], color=c, lw=1.6, label=f) for f, c in FINGER_COLOURS.items()]
    handles += [
        Line2D([], [], color="0.3", lw=0.8, ls="--", label="joint command"),
        Line2D([], [], color="0.3", lw=0.9, ls=":", label="object limit"),
    ]
    axes[0, -1].legend(handles=handles, loc="center right", fontsize=7, framealpha=0.9)
    axes[1, -1].legend(loc="lower right", fontsize=7)
    fig.suptitle(
        f"Slot-object grasps (cf. Fig. 5); feedback noise sd {noise_sd:.3g}; grey: hold windows", fontsize=10
    )
    return fig


def frontier_figure(frontier: Mapping[str, Mapping[str, object]], noise_sd: float) -> Figure:
    """``drift_rms`` (hold under noise) against ``retained_fraction`` (push along the manifold)."""
    fig = _figure(5.6, 4.0)
    ax = fig.subplots()
    styles = {
        "sshc": ("o-", "C0", "q_p_scale", "{:g}"),
        "sshc_adaptive": ("^-", "C2", "q_p_scale", "{:g}"),
        "inverse_feedback": ("s--", "C3", "cutoff_hz", "{:g} Hz"),
    }
    for name, (marker, colour, knob, fmt) in styles.items():
        if name not in frontier:
            continue
        data = frontier[name]
        x = np.asarray(data["retained_fraction"], dtype=float)
        y = np.asarray(data["drift_rms"], dtype=float)
        ax.plot(x, y, marker, color=colour, label=TITLES[name])
        for xi, yi, k in zip(x, y, data[knob], strict=True):  # type: ignore[call-overload]
            ax.annotate(fmt.format(k), (xi, yi), fontsize=6, xytext=(3, 3), textcoords="offset points")
    ax.set_xlabel("retained fraction of a push along the manifold")
    ax.set_ylabel("drift RMS under feedback noise (normalised)")
    ax.set_title(
        f"Compliance against drift (feedback noise sd {noise_sd:.3g});\n"
        "labels: $Q_p$ scale or low-pass cutoff",
        fontsize=9,
    )
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    return fig
