"""Figures of the fault study on any hand: one figure per fault family, clean and faulty runs overlaid.

Pure functions from computed runs to matplotlib figures; saving is the caller's job.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from matplotlib.artist import Artist
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Patch

from sshc.plotting.style import DOUBLE_COLUMN, PALETTE, paper_figure, paper_style
from sshc.scenarios.fault_study import FaultRun, FaultTask
from sshc.scenarios.fault_tasks import paper_fault_task
from sshc.scenarios.faults import Blackout, CommandStop, DeadJoint, NaNRegion, StuckSensor

__all__ = ["fault_family_figure", "fault_figures", "fault_spans", "shading_note"]

COLOURS = (PALETTE[2], PALETTE[1], PALETTE[0])
FAULT_SHADE = "#f4cccc"


def _runs_of(mask: np.ndarray, time: np.ndarray) -> list[tuple[float, float]]:
    """``(start, end)`` times of the runs of True in ``mask`` ``(T,)``, each sample one ``dt`` wide."""
    edges = np.diff(np.concatenate([[0], mask.astype(np.int8), [0]]))
    starts, stops = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)
    dt = float(time[1] - time[0]) if time.shape[0] > 1 else 0.0
    return [(float(time[a] - dt), float(time[b - 1])) for a, b in zip(starts, stops, strict=True)]


def fault_spans(run: FaultRun) -> list[tuple[float, float]]:
    """The time intervals during which the fault of ``run`` acts on its faulty run.

    Timed faults give their interval (a stuck sensor stays stuck to the end); a NaN region of the
    map gives the times the clean run's (or the faulty run's) control position ``p`` lies in the
    region: where the grasp crosses the broken part of the map (a safe controller steps around the
    region, so its own ``p`` may never be inside); faults that act at random samples throughout
    (dropouts, spikes, command glitches) give no interval.
    """
    fault = run.spec.fault
    if isinstance(fault, Blackout | DeadJoint | CommandStop):
        return [(fault.start, fault.start + fault.duration)]
    if isinstance(fault, StuckSensor):
        return [(fault.start, float(run.faulty.time[-1]))]
    if isinstance(fault, NaNRegion):
        lower, upper = np.asarray(fault.lower), np.asarray(fault.upper)
        inside = np.zeros(run.faulty.time.shape[0], dtype=bool)
        for traj in (run.clean, run.faulty):
            p = traj.position[: inside.shape[0]]
            inside[: p.shape[0]] |= np.all((p >= lower) & (p <= upper), axis=1)
        return _runs_of(inside, run.faulty.time)
    return []


def shading_note(runs: Sequence[FaultRun]) -> str:
    """The caption's account of the shading and ticks of a figure of ``runs``."""
    notes = []
    if any(isinstance(r.spec.fault, NaNRegion) for r in runs):
        notes.append("shaded: the grasp crosses the region where G is NaN")
    if any(fault_spans(r) and not isinstance(r.spec.fault, NaNRegion) for r in runs):
        notes.append("shaded: fault active")
    if any(not fault_spans(r) for r in runs):
        notes.append("unshaded: faults at random samples throughout")
    if any(not np.all(np.isfinite(r.faulty.feedback)) for r in runs):
        notes.append("ticks: samples with missing feedback")
    return "; ".join(notes)


@paper_style
def fault_family_figure(family: str, runs: Sequence[FaultRun], task: FaultTask | None = None) -> Figure:
    """One row per fault of ``family``: the actual positions of the joints ``task.view`` shows (the
    paper's hand by default: its three fingers) of the safe SSHC in the task's first base scenario,
    the clean run (thin, dashed) against the faulty run (solid), each joint's reference (the object)
    dotted; the fault's intervals (:func:`fault_spans`) shaded, samples with missing feedback
    ticked. Two-column print width."""
    view = (paper_fault_task() if task is None else task).view
    fig = paper_figure(DOUBLE_COLUMN, 1.5 * len(runs) + 0.8)
    axes = fig.subplots(len(runs), 1, sharex=True, squeeze=False)[:, 0]
    joints = list(view.joints)
    for ax, run in zip(axes, runs, strict=True):
        for span in fault_spans(run):
            ax.axvspan(*span, color=FAULT_SHADE, lw=0)
        for j, colour in zip(joints, COLOURS, strict=True):
            ax.plot(run.clean.time, run.clean.actual[:, j], color=colour, lw=0.7, ls="--", alpha=0.8)
            ax.plot(run.faulty.time, run.faulty.actual[:, j], color=colour, lw=1.2)
            if np.isfinite(view.references[j]):
                ax.axhline(view.references[j], color=colour, lw=0.6, ls=":")
        bad = ~np.all(np.isfinite(run.faulty.feedback), axis=1)
        if view.ylim is not None:
            ax.set_ylim(*view.ylim)
            top = view.ylim[1] - 0.1
        else:
            top = float(np.nanmax(run.clean.actual[:, joints])) + 0.1
        if np.any(bad):
            ax.plot(run.faulty.time[bad], np.full(int(bad.sum()), top), "|", color="0.3", ms=3)
        ax.set_title(run.spec.name.replace("_", " "), loc="left")
        ax.set_ylabel(view.ylabel)
    axes[-1].set_xlabel("time (s)")
    handles: list[Artist] = [
        Line2D([], [], color=c, lw=1.2, label=n) for n, c in zip(view.labels, COLOURS, strict=True)
    ]
    handles += [
        Line2D([], [], color="0.3", lw=1.2, label="with fault"),
        Line2D([], [], color="0.3", lw=0.7, ls="--", label="clean, same seed"),
        Line2D([], [], color="0.3", lw=0.6, ls=":", label=view.reference_label),
        Patch(color=FAULT_SHADE, label="fault active"),
    ]
    fig.legend(handles=handles, loc="outside lower center", ncols=4, frameon=False)
    fig.suptitle(f"Fault family '{family}': fault-tolerant SSHC {view.title}\n({shading_note(runs)})")
    return fig


def fault_figures(runs: Sequence[FaultRun], task: FaultTask | None = None) -> dict[str, Figure]:
    """``{family: figure}`` for every family present in ``runs``, in order of appearance (``task``
    as in :func:`fault_family_figure`)."""
    families: dict[str, list[FaultRun]] = {}
    for run in runs:
        families.setdefault(run.spec.family, []).append(run)
    return {family: fault_family_figure(family, members, task) for family, members in families.items()}
