"""Replay a recording: the controller of its configuration, re-run on the recorded inputs.

The controller is deterministic, so with the same code the outputs come back bit for bit;
:func:`replay` says whether they do and by how much they differ otherwise. A recording with the
controller's innovation diagnostics (format version 2) has them replayed and compared too (NaN
equal to NaN).
"""

from __future__ import annotations

import os
from typing import NamedTuple

import numpy as np

from sshc._validate import FloatArray
from sshc.diagnostics.live import NIS_COLUMNS, NisTracker
from sshc.runtime.config import build_controller, build_synergy, config_from_dict
from sshc.runtime.recording import Recording, read_recording

__all__ = ["ReplayResult", "plot_session", "replay"]


class ReplayResult(NamedTuple):
    """``identical``: outputs, estimates (and the innovation diagnostics, if recorded) equal bit
    for bit; ``max_output_diff`` (rad) and ``max_position_diff``; ``first_mismatch`` tick (-1 if
    none); the replayed ``outputs`` (T, N); ``nis_compared``: whether the recording had them;
    ``nis`` the replayed values of :data:`~sshc.diagnostics.live.NIS_COLUMNS` (T, 6)."""

    ticks: int
    identical: bool
    max_output_diff: float
    max_position_diff: float
    first_mismatch: int
    outputs: FloatArray
    nis_compared: bool = False
    nis: FloatArray | None = None


def replay(source: str | os.PathLike[str] | Recording) -> ReplayResult:
    """Re-run the recorded session's controller on its recorded commands and feedback."""
    rec = source if isinstance(source, Recording) else read_recording(source)
    config = config_from_dict(rec.metadata["config"])
    g = build_synergy(config)
    controller = build_controller(config, g)
    controller.reset()
    cmd, fb = rec.block("cmd"), rec.block("fb")
    out_rec, pos_rec = rec.block("out"), rec.block("pos")
    lower, upper = g.joint_limits.lower, g.joint_limits.upper
    outs = np.empty_like(out_rec)
    pos = np.empty_like(pos_rec)
    tracker = NisTracker.attach(controller) if config.loop.nis else None
    nis = np.full((cmd.shape[0], len(NIS_COLUMNS)), np.nan)
    for k in range(cmd.shape[0]):
        outs[k] = np.clip(controller.step(fb[k], cmd[k]), lower, upper)
        pos[k] = controller.position
        if tracker is not None:
            nis[k] = tracker.observe()
    same = np.all(outs == out_rec, axis=1) & np.all(pos == pos_rec, axis=1)
    compared = all(name in rec.columns for name in NIS_COLUMNS)
    if compared:
        nis_rec = np.stack([rec.column(name) for name in NIS_COLUMNS], axis=1)
        same &= np.all((nis == nis_rec) | (np.isnan(nis) & np.isnan(nis_rec)), axis=1)
    bad = np.flatnonzero(~same)
    return ReplayResult(
        ticks=int(cmd.shape[0]),
        identical=bool(same.all()),
        max_output_diff=float(np.max(np.abs(outs - out_rec))) if outs.size else 0.0,
        max_position_diff=float(np.max(np.abs(pos - pos_rec))) if pos.size else 0.0,
        first_mismatch=int(bad[0]) if bad.size else -1,
        outputs=outs,
        nis_compared=compared,
        nis=nis,
    )


def plot_session(rec: Recording, path: str | os.PathLike[str]) -> None:
    """A PNG of the session: commands, control-space estimate, joint commands against feedback,
    and per-tick latency with the watchdog's state."""
    from pathlib import Path

    from matplotlib.figure import Figure

    from sshc.cli.output import save_figure_atomic

    t = rec.column("t_s")
    fig = Figure(figsize=(9, 10))
    axes = fig.subplots(4, 1, sharex=True)
    axes[0].plot(t, rec.block("cmd"))
    axes[0].set_ylabel("command (1/s)")
    axes[1].plot(t, rec.block("pos"))
    axes[1].set_ylabel("estimate p")
    out, fb = rec.block("out"), rec.block("fb")
    for j in range(out.shape[1]):
        line = axes[2].plot(t, out[:, j], lw=1)[0]
        axes[2].plot(t, fb[:, j], ".", ms=1, color=line.get_color())
    axes[2].set_ylabel("joint command (line)\nfeedback (dots), rad")
    axes[3].plot(t, rec.column("latency_s") * 1e3, lw=0.8, label="latency")
    axes[3].fill_between(
        t,
        0,
        rec.column("watchdog") * np.nanmax(rec.column("latency_s") * 1e3),
        alpha=0.2,
        color="tab:red",
        label="watchdog",
    )
    axes[3].set_ylabel("ms")
    axes[3].set_xlabel("time (s)")
    axes[3].legend(loc="upper right")
    fig.tight_layout()
    save_figure_atomic(Path(path), fig, dpi=100)
