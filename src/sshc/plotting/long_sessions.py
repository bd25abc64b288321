"""Figures of the long sessions: wander over time with its p95 band, and false restarts.

Pure functions from the results of :func:`~sshc.scenarios.long_study.run_long_sessions` to
figures; nothing here simulates or writes files.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
from matplotlib.figure import Figure

from sshc.plotting.style import DOUBLE_COLUMN, PALETTE, paper_figure, paper_style

__all__ = ["restarts_figure", "wander_figure"]

TITLES = {
    "sshc": "SSHC (default, rest model)",
    "sshc_push": "SSHC, displacement test at rest",
    "filter": "filter alone",
}


def _longest_rest(entry: Mapping[str, Any]) -> str:
    rests = [k for k in entry if k.startswith("rest_")]
    return max(rests, key=lambda k: float(k[5:-3]))


@paper_style
def wander_figure(results: Mapping[str, Any], hand: str) -> Figure:
    """Control-space wander at rest against time: RMS over trials (line) and p95 (band edge), one
    panel per noise sd, one colour per controller (the longest rest session)."""
    levels = list(results)
    fig = paper_figure(DOUBLE_COLUMN, 2.7)
    axes = fig.subplots(1, len(levels), squeeze=False)[0]
    for ax, sd in zip(axes, levels, strict=True):
        for i, (name, entry) in enumerate(results[sd].items()):
            curve = entry[_longest_rest(entry)]["wander_curve"]
            t = np.asarray(curve["time_s"]) / 60.0
            colour = PALETTE[i % len(PALETTE)]
            ax.plot(t, curve["rms"], color=colour, label=TITLES.get(name, name))
            ax.fill_between(t, 0.0, curve["p95"], color=colour, alpha=0.15, linewidth=0)
        ax.set_title(f"{hand}, noise sd {float(sd):.3g}")
        ax.set_xlabel("rest, min")
        ax.set_yscale("symlog", linthresh=1e-3)
    axes[0].set_ylabel("wander (control space)")
    # Below the panels: inside one, the labels would cover its curves.
    handles, labels = axes[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="outside lower center", ncols=max(len(labels), 1), frameon=False)
    return fig


@paper_style
def restarts_figure(results: Mapping[str, Any], hand: str) -> Figure:
    """False push restarts per 5 minutes of rest (mean over trials, whisker to p95), per noise sd
    and controller (the longest rest session)."""
    levels = list(results)
    names = list(next(iter(results.values())))
    fig = paper_figure(DOUBLE_COLUMN, 2.2)
    ax = fig.subplots()
    width = 0.8 / max(len(names), 1)
    for i, name in enumerate(names):
        mean, p95 = [], []
        for sd in levels:
            entry = results[sd][name]
            stats = entry[_longest_rest(entry)]["false_restarts_per_5min"]
            mean.append(stats["mean"])
            p95.append(stats["p95"])
        x = np.arange(len(levels)) + (i - (len(names) - 1) / 2) * width
        lower = np.zeros(len(levels))
        upper = np.maximum(np.asarray(p95) - np.asarray(mean), 0.0)
        ax.bar(x, mean, width, color=PALETTE[i % len(PALETTE)], label=TITLES.get(name, name))
        ax.errorbar(x, mean, yerr=[lower, upper], fmt="none", ecolor="0.3", capsize=2, linewidth=0.8)
    ax.set_xticks(np.arange(len(levels)), [f"sd {float(sd):.3g}" for sd in levels])
    ax.set_ylabel("false restarts / 5 min")
    ax.set_title(f"{hand}: push restarts at rest with no push")
    ax.legend(frameon=False)
    return fig
