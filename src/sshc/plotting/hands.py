"""Figures for synergy maps and the 20-joint scenarios: pure functions from results to figures.

Nothing here simulates or writes files; the Agg canvas is attached directly (no pyplot state).
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from sshc.scenarios.hands import GRASP_HOLD, HandTask
from sshc.scenarios.simulate import Trajectory
from sshc.synergy.base import SynergyMap

__all__ = ["grasp_figure", "roc_curves_figure", "synergy_ends_figure"]

TITLES = {
    "sshc": "SSHC",
    "sshc_adaptive": "SSHC, adaptive Q",
    "integrator": "Integrator (Eq. 2)",
    "inverse_feedback": "Inverse feedback (Eq. 3)",
}


def _figure(width: float, height: float) -> Figure:
    fig = Figure(figsize=(width, height), layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def roc_curves_figure(g: SynergyMap, title: str, samples: int = 201) -> Figure:
    """Each joint's angle against the control coordinate of a one-dimensional map on [0, 1].

    Joints that do not move are drawn thin and grey; dotted lines mark the joint limits of the
    joints that move.
    """
    if g.n_controls != 1:
        raise ValueError(f"roc_curves_figure: needs a one-dimensional map, got M={g.n_controls}")
    box = g.control_box
    x = np.linspace(float(box.lower[0]), float(box.upper[0]), samples)
    q = np.asarray(g.evaluate_batch(x[:, None]))
    fig = _figure(7.5, 4.8)
    ax = fig.subplots()
    moving = np.ptp(q, axis=0) > 1e-9
    colours = iter(f"C{i % 10}" for i in range(g.n_joints))
    for j, name in enumerate(g.joint_names):
        if not moving[j]:
            ax.plot(x, q[:, j], color="0.8", lw=0.6)
            continue
        colour = next(colours)
        ax.plot(x, q[:, j], color=colour, lw=1.4, label=name)
        for bound in (g.joint_limits.lower[j], g.joint_limits.upper[j]):
            if q[:, j].min() - 0.3 <= bound <= q[:, j].max() + 0.3:
                ax.axhline(bound, color=colour, lw=0.6, ls=":")
    ax.set_xlabel("control coordinate (0 = open, 1 = closed)")
    ax.set_ylabel("joint angle (rad)")
    ax.set_title(title, fontsize=10)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=6, ncol=2, loc="upper left", framealpha=0.9)
    return fig


def synergy_ends_figure(g: SynergyMap, title: str) -> Figure:
    """The posture at the lower and upper end of each control dimension (others at the box's
    nearest point to 0), one panel per dimension, with the joint limits as a grey band."""
    m = g.n_controls
    fig = _figure(9.0, 1.9 * m + 1.0)
    axes = np.atleast_1d(fig.subplots(m, 1, sharex=True, squeeze=False)[:, 0])
    base = g.control_box.clip(np.zeros(m))
    idx = np.arange(g.n_joints)
    lim = g.joint_limits
    for i, ax in enumerate(axes):
        ax.bar(idx, lim.upper - lim.lower, bottom=lim.lower, color="0.92", width=0.9, label="joint limits")
        for end, colour, offset in (("lower", "C0", -0.2), ("upper", "C3", 0.2)):
            p = base.copy()
            p[i] = getattr(g.control_box, end)[i]
            ax.bar(idx + offset, np.asarray(g(p)), width=0.4, color=colour, label=f"p{i + 1} = {p[i]:.3g}")
        ax.set_ylabel("rad")
        ax.legend(fontsize=6, loc="upper right", ncol=3)
        ax.set_title(f"dimension {i + 1}", fontsize=8)
    axes[-1].set_xticks(idx, g.joint_names, rotation=70, fontsize=6)
    fig.suptitle(title, fontsize=10)
    return fig


def grasp_figure(trajectories: Mapping[str, Trajectory], task: HandTask, noise_sd: float) -> Figure:
    """The grasp scenario: the stopped joints (solid) and the free flexion joints (thin) against
    time, joint command dashed, one column per controller; grey band: the hold window."""
    fig = _figure(4.2 * len(trajectories), 4.2)
    axes = fig.subplots(1, len(trajectories), sharey=True, squeeze=False)[0]
    stopped = list(task.stopped_joints)
    contact = task.contact
    for ax, (name, traj) in zip(axes, trajectories.items(), strict=True):
        ax.axvspan(*GRASP_HOLD, color="0.92", lw=0)
        moving = np.flatnonzero(np.ptp(traj.actual, axis=0) > 0.05).tolist()
        for free in moving:
            if free not in stopped:
                ax.plot(traj.time, traj.actual[:, free], color="0.6", lw=0.6)
        for k, j in enumerate(stopped):
            colour = f"C{k % 10}"
            ax.plot(traj.time, traj.actual[:, j], color=colour, lw=1.5, label=task.synergy.joint_names[j])
            ax.plot(traj.time, traj.joint_command[:, j], color=colour, lw=0.8, ls="--")
            ax.axhline(contact[j], color=colour, lw=0.6, ls=":")
        ax.set_title(TITLES.get(name, name), fontsize=10)
        ax.set_xlabel("time (s)")
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("joint angle (rad)")
    axes[-1].legend(fontsize=6, loc="lower right")
    fig.suptitle(
        f"{task.name}: object stops the coloured joints early (dotted: contact; dashed: command; "
        f"grey: free joints); feedback noise sd {noise_sd:g} rad",
        fontsize=9,
    )
    return fig
