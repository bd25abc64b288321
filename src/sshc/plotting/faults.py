"""Figures of the fault study: one figure per fault family, clean and faulty fig5 runs overlaid.

Pure functions from computed runs to matplotlib figures; saving is the caller's job.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.lines import Line2D

from sshc.scenarios import paper
from sshc.scenarios.fault_trials import FaultRun
from sshc.scenarios.faults import Blackout, CommandStop, DeadJoint, StuckSensor

__all__ = ["fault_family_figure", "fault_figures"]

FINGER_COLOURS = ("#1b9e77", "#d95f02", "#7570b3")
FINGERS = ("middle", "index", "thumb")


def _span(run: FaultRun) -> tuple[float, float] | None:
    fault = run.spec.fault
    if isinstance(fault, Blackout | DeadJoint | CommandStop):
        return fault.start, fault.start + fault.duration
    if isinstance(fault, StuckSensor):
        return fault.start, float(run.faulty.time[-1])
    return None


def fault_family_figure(family: str, runs: Sequence[FaultRun]) -> Figure:
    """One row per fault of ``family``: actual finger positions of the safe SSHC in fig5, the
    clean run (thin, dashed) against the faulty run (solid); the fault's interval shaded."""
    fig = Figure(figsize=(9.0, 2.4 * len(runs) + 0.6), layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(len(runs), 1, sharex=True, squeeze=False)[:, 0]
    for ax, run in zip(axes, runs, strict=True):
        span = _span(run)
        if span is not None:
            ax.axvspan(*span, color="#f4cccc", lw=0)
        for i, colour in enumerate(FINGER_COLOURS):
            ax.plot(run.clean.time, run.clean.actual[:, i], color=colour, lw=0.9, ls="--", alpha=0.8)
            ax.plot(run.faulty.time, run.faulty.actual[:, i], color=colour, lw=1.5)
            ax.axhline(paper.OBJECT_LIMITS[i], color=colour, lw=0.7, ls=":")
        bad = ~np.all(np.isfinite(run.faulty.feedback), axis=1)
        if np.any(bad):
            ax.plot(run.faulty.time[bad], np.full(int(bad.sum()), 1.1), "|", color="0.3", ms=4)
        ax.set_ylim(-1.05, 1.2)
        ax.set_title(run.spec.name.replace("_", " "), fontsize=9)
        ax.set_ylabel("finger position")
    axes[-1].set_xlabel("time (s)")
    handles = [Line2D([], [], color=c, lw=1.5, label=f) for f, c in zip(FINGERS, FINGER_COLOURS, strict=True)]
    handles += [
        Line2D([], [], color="0.3", lw=1.5, label="with fault"),
        Line2D([], [], color="0.3", lw=0.9, ls="--", label="clean, same seed"),
    ]
    axes[0].legend(handles=handles, loc="lower right", fontsize=7, ncols=2, framealpha=0.9)
    fig.suptitle(
        f"Fault family '{family}': fault-tolerant SSHC in the fig5 grasps "
        "(shaded: fault active; ticks: samples with missing feedback)",
        fontsize=9,
    )
    return fig


def fault_figures(runs: Sequence[FaultRun]) -> dict[str, Figure]:
    """``{family: figure}`` for every family present in ``runs``, in order of appearance."""
    families: dict[str, list[FaultRun]] = {}
    for run in runs:
        families.setdefault(run.spec.family, []).append(run)
    return {family: fault_family_figure(family, members) for family, members in families.items()}
