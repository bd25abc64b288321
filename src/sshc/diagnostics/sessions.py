"""Recorded sessions as arrays: a runtime recording (CSV) or an ``.npz`` of two arrays.

:func:`read_session` returns the ``(T, N)`` feedback and ``(T, M)`` commands a diagnosis or a
noise fit runs on, and the innovation diagnostics the runtime recorded live, if any; anything
malformed is a one-line ``ValueError`` naming the file.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from sshc._validate import FloatArray

__all__ = ["Session", "read_session"]


class Session(NamedTuple):
    """``feedback`` ``(T, N)`` and ``commands`` ``(T, M)`` (NaN: missing); ``dt`` s, or None if unknown;
    ``nis`` ``(T, 6)``: the recorded columns :data:`~sshc.diagnostics.live.NIS_COLUMNS` of a
    runtime recording that has them (the controller as it ran), else None; ``metadata``: a
    recording's header (its runtime configuration under ``"config"``), None for an ``.npz``."""

    feedback: FloatArray
    commands: FloatArray
    dt: float | None
    nis: FloatArray | None = None
    metadata: dict[str, Any] | None = None


def read_session(path: str | os.PathLike[str]) -> Session:
    """Read a recording (``sshc run --record``) or an ``.npz`` with ``feedback`` and ``commands``."""
    where = os.fspath(path)
    p = Path(path)
    nis: FloatArray | None = None
    metadata: dict[str, Any] | None = None
    if p.suffix == ".npz":
        try:
            with np.load(p, allow_pickle=False) as data:
                missing = [k for k in ("feedback", "commands") if k not in data.files]
                if missing:
                    raise ValueError(f"{where}: no array {missing[0]!r} (has {sorted(data.files)})")
                fb: FloatArray = np.asarray(data["feedback"], dtype=np.float64)
                cmd: FloatArray = np.asarray(data["commands"], dtype=np.float64)
                dt = float(data["dt"]) if "dt" in data.files else None
        except OSError as exc:
            raise ValueError(f"{where}: cannot read ({exc.strerror or exc})") from None
        except (EOFError, ValueError) as exc:
            if str(exc).startswith(where):
                raise
            raise ValueError(f"{where}: not a readable .npz ({exc})") from None
    else:
        from sshc.diagnostics.live import NIS_COLUMNS
        from sshc.runtime.recording import read_recording

        rec = read_recording(p)
        metadata = rec.metadata
        fb, cmd = rec.block("fb"), rec.block("cmd")
        if all(name in rec.columns for name in NIS_COLUMNS):
            nis = np.stack([rec.column(name) for name in NIS_COLUMNS], axis=1)
        t: FloatArray = rec.column("t_s") if "t_s" in rec.columns else np.zeros(0)
        dt = float(np.median(np.diff(t))) if t.size > 1 else None
    if fb.ndim != 2 or cmd.ndim != 2:
        raise ValueError(
            f"{where}: feedback and commands must be 2-D (T, N) and (T, M), got {fb.shape}, {cmd.shape}"
        )
    if fb.shape[0] != cmd.shape[0]:
        raise ValueError(f"{where}: {fb.shape[0]} feedback rows but {cmd.shape[0]} command rows")
    if fb.shape[0] < 2 or fb.shape[1] < 1 or cmd.shape[1] < 1:
        raise ValueError(
            f"{where}: needs at least 2 steps, 1 joint and 1 control dimension, got {fb.shape}, {cmd.shape}"
        )
    if np.isinf(fb).any() or np.isinf(cmd).any():
        raise ValueError(f"{where}: infinite values (use NaN for a missing input)")
    return Session(fb, cmd, dt, nis, metadata)
