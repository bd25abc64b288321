"""Figures of the physics-simulated grasps: joint trajectories with contact periods shaded.

Pure functions from recorded runs (:class:`sshc.sim.runs.GraspRun`) to figures; nothing
here simulates or writes files.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np
from matplotlib.figure import Figure

from sshc.plotting.style import DOUBLE_COLUMN, paper_figure, paper_style
from sshc.sim.plant import PARTS
from sshc.sim.runs import GraspRun

__all__ = ["contact_intervals", "joint_trajectory_figure"]

#: Legends sit right of their panels, clear of the data.
OUTSIDE: dict[str, object] = {"loc": "upper left", "bbox_to_anchor": (1.01, 1.0), "frameon": False}

TITLES = {"sshc": "SSHC", "integrator": "Integrator", "inverse_feedback": "Inverse feedback"}


def contact_intervals(touching: np.ndarray, time: np.ndarray) -> list[tuple[float, float]]:
    """Start and end times of the runs of True in ``touching`` ``(T,)``."""
    edges = np.diff(np.concatenate([[0], touching.astype(np.int8), [0]]))
    starts, stops = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)
    dt = float(time[1] - time[0]) if time.shape[0] > 1 else 0.0
    return [(float(time[a] - dt), float(time[b - 1])) for a, b in zip(starts, stops, strict=True)]


def _short(name: str, finger: str) -> str:
    """A joint's name without the model prefix and the finger (``INDEX_MCP`` -> ``MCP``)."""
    bare = name.removeprefix("robot0:")
    for prefix in (finger.upper() + "_", finger.lower() + "_"):
        bare = bare.removeprefix(prefix)
    return bare


@paper_style
def joint_trajectory_figure(
    run: GraspRun,
    finger_joints: Mapping[str, Sequence[int]],
    joint_names: Sequence[str],
    fingers: Sequence[str] = ("index", "middle", "thumb"),
) -> Figure:
    """Control-space position, then per finger commanded (dashed) and actual (solid) joint angles
    with the periods the finger touches the object shaded, then contact forces per finger.
    Two-column print width."""
    rows = 2 + len(fingers)
    fig = paper_figure(DOUBLE_COLUMN, 1.35 * rows + 0.5)
    axes = fig.subplots(rows, 1, sharex=True)
    t = run.time
    ax = axes[0]
    for i in range(run.position.shape[1]):
        ax.plot(t, run.position[:, i], label=f"p{i + 1}")
    ax.set_ylabel("control p")
    ax.legend(**OUTSIDE)
    touching = run.touching()
    for ax, finger in zip(axes[1:-1], fingers, strict=True):
        col = PARTS.index(finger)
        for a, b in contact_intervals(touching[:, col], t):
            ax.axvspan(a, b, color="tab:orange", alpha=0.2, lw=0)
        for k, j in enumerate(finger_joints[finger]):
            color = f"C{k}"
            ax.plot(t, run.actual[:, j], color=color, lw=1.2, label=_short(str(joint_names[j]), finger))
            ax.plot(t, run.joint_command[:, j], color=color, lw=0.9, ls="--")
        ax.set_ylabel(f"{finger} (rad)")
        ax.legend(**OUTSIDE)
    ax = axes[-1]
    for i, part in enumerate(PARTS):
        if run.contact_force[:, i].max() > 0:
            ax.plot(t, run.contact_force[:, i], label=part)
    ax.set_ylabel("contact force (N)")
    ax.set_xlabel("time (s)")
    if ax.get_lines():
        ax.legend(**OUTSIDE)
    else:
        ax.text(0.5, 0.5, "no contact", transform=ax.transAxes, ha="center", va="center", color="0.4")
    for name, (a, b) in run.phases.items():
        for axis in axes:
            axis.axvline(t[min(a, t.shape[0] - 1)], color="grey", lw=0.5, ls=":")
        axes[0].text(
            t[min(a, t.shape[0] - 1)], 1.02, name, transform=axes[0].get_xaxis_transform(), va="bottom"
        )
        del b
    title = TITLES.get(run.controller, run.controller)
    fig.suptitle(f"{run.hand} hand, {run.scenario}: {title} (shaded: finger touches the object)")
    return fig
