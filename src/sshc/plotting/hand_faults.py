"""Figures of the fault study on a 20-joint hand: one per fault family, clean and faulty grasps.

Pure functions from computed runs to matplotlib figures; saving is the caller's job.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from matplotlib.artist import Artist
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Patch

from sshc.plotting.faults import FAULT_SHADE, fault_spans, shading_note
from sshc.plotting.style import DOUBLE_COLUMN, PALETTE, paper_figure, paper_style
from sshc.scenarios.fault_trials import FaultRun
from sshc.scenarios.hand_faults import STUCK_JOINT
from sshc.scenarios.hands import HandTask

__all__ = ["hand_fault_family_figure", "hand_fault_figures"]

COLOURS = (PALETTE[2], PALETTE[1], PALETTE[0])
#: A free flexion joint shown besides the stopped one and the stuck one (``LITTLE_MCP``).
FREE_JOINT = 13


def _joints(task: HandTask) -> tuple[int, ...]:
    return (task.stopped_joints[0], STUCK_JOINT, FREE_JOINT)


@paper_style
def hand_fault_family_figure(family: str, runs: Sequence[FaultRun], task: HandTask) -> Figure:
    """One row per fault of ``family``: actual angles (rad) of three joints of the safe SSHC in the
    grasp scenario (the first stopped joint, with its contact angle dotted, and two free flexion
    joints), the clean run (thin, dashed) against the faulty run (solid); the fault's interval
    intervals (:func:`~sshc.plotting.faults.fault_spans`) shaded, samples with missing feedback
    ticked. Two-column print width."""
    fig = paper_figure(DOUBLE_COLUMN, 1.5 * len(runs) + 0.8)
    axes = fig.subplots(len(runs), 1, sharex=True, squeeze=False)[:, 0]
    joints = _joints(task)
    names = [task.synergy.joint_names[j] for j in joints]
    contact = task.contact
    for ax, run in zip(axes, runs, strict=True):
        for span in fault_spans(run):
            ax.axvspan(*span, color=FAULT_SHADE, lw=0)
        for j, colour in zip(joints, COLOURS, strict=True):
            ax.plot(run.clean.time, run.clean.actual[:, j], color=colour, lw=0.7, ls="--", alpha=0.8)
            ax.plot(run.faulty.time, run.faulty.actual[:, j], color=colour, lw=1.2)
            if np.isfinite(contact[j]):
                ax.axhline(contact[j], color=colour, lw=0.6, ls=":")
        bad = ~np.all(np.isfinite(run.faulty.feedback), axis=1)
        top = float(np.nanmax(run.clean.actual[:, list(joints)])) + 0.1
        if np.any(bad):
            ax.plot(run.faulty.time[bad], np.full(int(bad.sum()), top), "|", color="0.3", ms=3)
        ax.set_title(run.spec.name.replace("_", " "), loc="left")
        ax.set_ylabel("angle (rad)")
    axes[-1].set_xlabel("time (s)")
    handles: list[Artist] = [
        Line2D([], [], color=c, lw=1.2, label=n) for n, c in zip(names, COLOURS, strict=True)
    ]
    handles += [
        Line2D([], [], color="0.3", lw=1.2, label="with fault"),
        Line2D([], [], color="0.3", lw=0.7, ls="--", label="clean, same seed"),
        Line2D([], [], color="0.3", lw=0.6, ls=":", label="object contact"),
        Patch(color=FAULT_SHADE, label="fault active"),
    ]
    fig.legend(handles=handles, loc="outside lower center", ncols=4, frameon=False)
    fig.suptitle(f"Fault family '{family}': fault-tolerant SSHC, {task.name}, grasp\n({shading_note(runs)})")
    return fig


def hand_fault_figures(runs: Sequence[FaultRun], task: HandTask) -> dict[str, Figure]:
    """``{family: figure}`` for every family present in ``runs``, in order of appearance."""
    families: dict[str, list[FaultRun]] = {}
    for run in runs:
        families.setdefault(run.spec.family, []).append(run)
    return {family: hand_fault_family_figure(family, members, task) for family, members in families.items()}
