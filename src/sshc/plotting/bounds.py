"""Figures of the bound: the push-detection ROC, the per-trial tails, the frontier with its bound."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
from matplotlib.figure import Figure

from sshc.plotting.style import PALETTE, SINGLE_COLUMN, paper_figure, paper_style

__all__ = ["bound_frontier_figure", "roc_figure", "tails_figure"]


@paper_style
def roc_figure(roc: Mapping[str, Any]) -> Figure:
    """Detection probability of the ``along`` push against false alarms per minute at rest: the
    analytic bound, the Bayes detectors (told the direction; told only that one joint is pushed,
    if ``roc`` has ``bayes_bank``), the SSHC's threshold sweep and its operating point."""
    fig = paper_figure(SINGLE_COLUMN, 3.3)
    ax = fig.subplots()
    bound, bayes = roc["bound"], roc["bayes"]
    ax.plot(bound["false_alarms_per_min"], bound["detection"], "-", color="k", label="bound (told the onset)")
    detectors = (
        ("bayes", "o-", PALETTE[2], "told the direction"),
        ("bayes_bank", "v-", PALETTE[3], "told one joint"),
    )
    for key, marker, colour, told in detectors:
        if key not in roc:
            continue
        fa = np.asarray(roc[key]["false_alarms_per_min"], dtype=float)
        keep = fa > 0  # a rate of 0 has no place on the log axis
        detection = np.asarray(roc[key]["detection"])[keep]
        ax.plot(fa[keep], detection, marker, ms=2.5, color=colour, label=f"Bayes detector, {told}")
    sweep = roc.get("sshc_sweep", [])
    if sweep:
        x = [max(p["false_alarms_per_min"], 1e-3) for p in sweep]
        ax.plot(
            x, [p["detection"] for p in sweep], "s--", ms=3, color=PALETTE[0], label="SSHC, threshold swept"
        )
        for p, xi in zip(sweep, x, strict=True):
            ax.annotate(
                f"{p['threshold']:g}",
                (xi, p["detection"]),
                fontsize=7,
                xytext=(3, -8),
                textcoords="offset points",
                color=PALETTE[0],
            )
    own = roc["sshc"]
    ax.plot(
        [max(own["false_alarms_per_min"], 1e-3)],
        [own["detection"]],
        "*",
        ms=9,
        color=PALETTE[1],
        label="SSHC (default)",
    )
    ax.set_xscale("log")
    ax.set_ylim(0.0, 1.02)
    ax.set_xlabel("false alarms per minute at rest")
    ax.set_ylabel("P(detect push during it)")
    ax.set_title(f"Push 0.3 along, 1 s (d' = {bayes['d_prime']:.2f})")
    ax.grid(alpha=0.3, lw=0.5)
    fig.legend(loc="outside lower center", ncols=2, frameon=False, title="SSHC labels: threshold (nats)")
    return fig


@paper_style
def tails_figure(tails: Mapping[str, Any], controller: str = "sshc") -> Figure:
    """Per-trial release latencies per hold time and the along retained fractions, with p95 / p05."""
    fig = paper_figure(SINGLE_COLUMN * 2, 2.6)
    left, right = fig.subplots(1, 2)
    release = tails["release"][controller]
    holds = list(release)
    for i, key in enumerate(holds):
        values = np.array([np.nan if v is None else v for v in release[key]["latency_s"]], dtype=float)
        finite = values[np.isfinite(values)]
        jitter = np.random.default_rng(i).uniform(-0.15, 0.15, finite.size)
        left.plot(i + jitter, finite, ".", ms=2, color=PALETTE[0], alpha=0.6)
        p95 = release[key]["p95"]
        if p95 is not None and np.isfinite(p95):
            left.plot([i - 0.3, i + 0.3], [p95, p95], "-", color=PALETTE[1], lw=1.2)
        never = int(release[key]["never"])
        if never:
            left.annotate(f"{never} never", (i, 0.02), ha="center", fontsize=7)
    left.axhline(0.25, color="0.3", ls=":", lw=0.8)
    left.set_xticks(range(len(holds)), [k.replace("T", "T = ") + " s" for k in holds])
    left.set_ylabel("release latency (s)")
    left.set_title("Release, per trial (bar: p95; dotted: 0.25 s)")
    along = np.asarray(tails["along"][controller]["retained_fraction"], dtype=float)
    right.hist(along, bins=20, color=PALETTE[0], alpha=0.8)
    right.axvline(tails["along"][controller]["mean"], color=PALETTE[1], lw=1.2, label="mean")
    right.axvline(tails["along"][controller]["p05"], color=PALETTE[1], ls="--", lw=1.0, label="p05")
    right.axvline(0.6, color="0.3", ls=":", lw=0.8, label="0.6")
    right.set_xlabel("retained fraction of the along push")
    right.set_ylabel("trials")
    right.set_title(f"Along, {along.size} trials")
    right.legend(frameon=False)
    return fig


@paper_style
def bound_frontier_figure(frontier: Mapping[str, Any]) -> Figure:
    """Drift under noise against the retained fraction: the default SSHC (the rest model) over its
    push test's threshold (each point labelled with it), the SSHC with the displacement test at rest
    and the paper's filter over their ``Q_p`` sweeps, inverse feedback over its cutoff (mean over
    seeds, bars: range), and the Bayes detectors' curves over their thresholds (told the push; told
    only one joint, if present)."""
    fig = paper_figure(SINGLE_COLUMN, 3.1)
    ax = fig.subplots()
    styles = {
        "sshc": ("D-", PALETTE[3], "SSHC (default, rest model)"),
        "sshc_push": ("o-", PALETTE[0], "SSHC, displacement test"),
        "paper_filter": ("^-", PALETTE[4], "paper's filter"),
        "inverse_feedback": ("s--", PALETTE[1], "inverse feedback"),
    }
    for name, (marker, colour, label) in styles.items():
        if name not in frontier:
            continue
        data = frontier[name]
        x, y = np.asarray(data["retained_fraction"]), np.asarray(data["drift_rms"])
        (xl, xh), (yl, yh) = data["retained_fraction_range"], data["drift_rms_range"]
        ax.errorbar(
            x,
            y,
            xerr=[x - np.asarray(xl), np.asarray(xh) - x],
            yerr=[y - np.asarray(yl), np.asarray(yh) - y],
            fmt=marker,
            color=colour,
            ms=3,
            lw=0.8,
            capsize=1.5,
            label=label,
        )
        for h, xi, yi in zip(data.get("threshold", ()), x, y, strict=False):
            ax.annotate(f"{h:g}", (xi, yi), xytext=(3, 3), textcoords="offset points", color=colour)
    bayes = frontier["bayes"]
    ax.plot(
        bayes["retained_fraction"],
        bayes["drift_rms"],
        ".-",
        color=PALETTE[2],
        ms=3,
        label="Bayes detector (told the push)",
    )
    bank = frontier.get("bayes_bank")
    if bank is not None:
        ax.plot(
            bank["retained_fraction"],
            bank["drift_rms"],
            "v-",
            color=PALETTE[5],
            ms=3,
            label="Bayes detector (told one joint)",
        )
    ax.set_yscale("symlog", linthresh=1e-3)
    ax.set_xlabel("retained fraction of a push along the manifold")
    ax.set_ylabel("drift RMS of a 10 s hold (normalised)")
    config = frontier.get("config", {})
    seeds, trials = config.get("seeds", []), config.get("trials")
    per_point = f", {trials} trials per point" if trials else ""
    ax.set_title(f"Compliance against drift ({len(seeds)} seeds{per_point})")
    ax.grid(alpha=0.3, lw=0.5)
    fig.legend(loc="outside lower center", ncols=2, frameon=False)
    return fig
