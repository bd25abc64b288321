"""Figures for synergy maps and the 20-joint scenarios: pure functions from results to figures.

Nothing here simulates or writes files; the Agg canvas is attached directly (no pyplot state).
Every figure is drawn at its printed size (:mod:`sshc.plotting.style`).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np
from matplotlib.artist import Artist
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Patch

from sshc.plotting.style import DOUBLE_COLUMN, PALETTE, paper_figure, paper_style
from sshc.scenarios.hands import GRASP_HOLD, HandTask
from sshc.scenarios.simulate import Trajectory
from sshc.synergy.base import SynergyMap

__all__ = ["grasp_figure", "roc_curves_figure", "synergy_ends_figure"]

LINESTYLES = ("-", "--", "-.")

TITLES = {
    "sshc": "SSHC",
    "sshc_adaptive": "SSHC, adaptive Q",
    "integrator": "Integrator (Eq. 2)",
    "inverse_feedback": "Inverse feedback (Eq. 3)",
}


def _groups(names: Sequence[str]) -> dict[str, list[int]]:
    """Joints grouped by finger: the name's part before the first ``_`` (``INDEX_MCP`` ->
    ``INDEX``); names without one go in groups of four in order."""
    groups: dict[str, list[int]] = {}
    for j, name in enumerate(names):
        key = name.split("_", 1)[0] if "_" in name else f"joints {4 * (j // 4)}-{4 * (j // 4) + 3}"
        groups.setdefault(key, []).append(j)
    return groups


def _role(name: str) -> str:
    """The joint's role within its finger: the name after the finger (``INDEX_MCP`` -> ``MCP``)."""
    return name.split("_", 1)[1] if "_" in name else name


@paper_style
def roc_curves_figure(g: SynergyMap, title: str, samples: int = 201) -> Figure:
    """Each joint's angle against the control coordinate of a one-dimensional map, one panel per
    finger, two-column print width.

    A joint's colour and line style name its role in the finger (MCP, PIP, ...; the shared legend
    outside the panels); joints that do not move are drawn thin and grey; each moving joint's
    limits inside the plotted range are dotted lines of its colour (legend: "joint limit").
    """
    if g.n_controls != 1:
        raise ValueError(f"roc_curves_figure: needs a one-dimensional map, got M={g.n_controls}")
    box = g.control_box
    x = np.linspace(float(box.lower[0]), float(box.upper[0]), samples)
    q = np.asarray(g.evaluate_batch(x[:, None]))
    names = [str(n) for n in g.joint_names]
    groups = _groups(names)
    moving = np.ptp(q, axis=0) > 1e-9
    roles = list(dict.fromkeys(_role(names[j]) for j in range(len(names)) if moving[j]))
    styles = {
        r: (PALETTE[i % len(PALETTE)], LINESTYLES[i // len(PALETTE) % len(LINESTYLES)])
        for i, r in enumerate(roles)
    }
    n_cols = 3
    n_rows = -(-(len(groups) + 1) // n_cols)
    fig = paper_figure(DOUBLE_COLUMN, 1.65 * n_rows + 0.5)
    axes = fig.subplots(n_rows, n_cols, sharex=True, sharey=True, squeeze=False).ravel()
    for ax, (finger, joints) in zip(axes, groups.items(), strict=False):
        for j in joints:
            if not moving[j]:
                ax.plot(x, q[:, j], color="0.75", lw=0.6)
                continue
            colour, ls = styles[_role(names[j])]
            ax.plot(x, q[:, j], color=colour, ls=ls, lw=1.2, label=names[j])
            for bound in (g.joint_limits.lower[j], g.joint_limits.upper[j]):
                if q[:, j].min() - 0.3 <= bound <= q[:, j].max() + 0.3:
                    ax.axhline(bound, color=colour, lw=0.7, ls=":")
        ax.set_title(finger.lower() if finger.isupper() else finger)
        ax.grid(alpha=0.3, lw=0.5)
    used = len(groups)
    for ax in axes[used:]:
        ax.axis("off")
    for ax in axes[::n_cols]:
        ax.set_ylabel("joint angle (rad)")
    for ax in axes[used - n_cols : used]:
        ax.tick_params(labelbottom=True)
        ax.set_xlabel("control (0 = open, 1 = closed)")
    handles: list[Artist] = [Line2D([], [], color=c, ls=ls, lw=1.2, label=r) for r, (c, ls) in styles.items()]
    handles += [
        Line2D([], [], color="0.4", lw=0.7, ls=":", label="joint limit (its colour)"),
        Line2D([], [], color="0.75", lw=0.6, label="joint does not move"),
    ]
    axes[used].legend(handles=handles, loc="center", ncols=2, frameon=False, title="joint")
    fig.suptitle(title)
    return fig


@paper_style
def synergy_ends_figure(g: SynergyMap, title: str) -> Figure:
    """The posture at the lower and upper end of each control dimension (others at the box's
    nearest point to 0), one panel per dimension, with the joint limits as a grey band; two-column
    print width, one legend per panel above it."""
    m = g.n_controls
    n = g.n_joints
    fig = paper_figure(DOUBLE_COLUMN, 1.45 * m + 0.9)
    axes = np.atleast_1d(fig.subplots(m, 1, sharex=True, squeeze=False)[:, 0])
    base = g.control_box.clip(np.zeros(m))
    idx = np.arange(n)
    lim = g.joint_limits
    for i, ax in enumerate(axes):
        ax.bar(idx, lim.upper - lim.lower, bottom=lim.lower, color="0.9", width=0.9, label="joint limits")
        for end, colour, offset in (("lower", PALETTE[0], -0.2), ("upper", PALETTE[1], 0.2)):
            p = base.copy()
            p[i] = getattr(g.control_box, end)[i]
            ax.bar(idx + offset, np.asarray(g(p)), width=0.4, color=colour, label=f"p{i + 1} = {p[i]:.3g}")
        ax.set_ylabel("angle (rad)")
        ax.legend(loc="lower left", bbox_to_anchor=(0.0, 1.0), ncols=3, frameon=False, borderaxespad=0.1)
        ax.set_title(f"dimension {i + 1}", loc="right")
        ax.grid(axis="y", alpha=0.3, lw=0.5)
    axes[-1].set_xticks(idx, [str(name) for name in g.joint_names], rotation=90)
    axes[-1].set_xlim(-0.6, n - 0.4)
    fig.suptitle(title)
    return fig


@paper_style
def grasp_figure(trajectories: Mapping[str, Trajectory], task: HandTask, noise_sd: float) -> Figure:
    """The grasp scenario: the stopped joints (solid) and the free flexion joints (thin) against
    time, joint command dashed, one column per controller; grey band: the hold window. Two-column
    print width; the legend below the panels."""
    fig = paper_figure(DOUBLE_COLUMN, 3.0)
    axes = fig.subplots(1, len(trajectories), sharey=True, squeeze=False)[0]
    stopped = list(task.stopped_joints)
    contact = task.contact
    for ax, (name, traj) in zip(axes, trajectories.items(), strict=True):
        ax.axvspan(*GRASP_HOLD, color="0.9", lw=0)
        moving = np.flatnonzero(np.ptp(traj.actual, axis=0) > 0.05).tolist()
        for free in moving:
            if free not in stopped:
                ax.plot(traj.time, traj.actual[:, free], color="0.65", lw=0.5)
        for k, j in enumerate(stopped):
            colour = PALETTE[k % len(PALETTE)]
            ax.plot(traj.time, traj.actual[:, j], color=colour, lw=1.2, label=task.synergy.joint_names[j])
            ax.plot(traj.time, traj.joint_command[:, j], color=colour, lw=0.6, ls="--")
            ax.axhline(contact[j], color=colour, lw=0.7, ls=":")
        ax.set_title(TITLES.get(name, name))
        ax.set_xlabel("time (s)")
        ax.grid(alpha=0.3, lw=0.5)
    axes[0].set_ylabel("joint angle (rad)")
    handles: list[Artist] = list(axes[0].get_legend_handles_labels()[0])
    handles += [
        Line2D([], [], color="0.3", lw=0.6, ls="--", label="joint command"),
        Line2D([], [], color="0.3", lw=0.7, ls=":", label="object contact"),
        Line2D([], [], color="0.65", lw=0.5, label="free joints"),
        Patch(color="0.9", label="hold window"),
    ]
    fig.legend(handles=handles, loc="outside lower center", ncols=4, frameon=False)
    fig.suptitle(f"{task.name}: the object stops the coloured joints; feedback noise sd {noise_sd:g} rad")
    return fig
