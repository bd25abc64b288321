"""Command sources needing no decoder: a scripted velocity profile and the keyboard.

A profile is ``(T, M)`` velocities, one row per tick; after its end the command is zero (the
hand holds). :func:`grasp_open_profile` is the built-in one: rest, close along control dimension
0, grip lightly, open again. A CSV profile has a header ``t,v0,...`` (seconds, then one column
per control dimension) and is sampled with a zero-order hold at the tick times ``k dt``.
"""

from __future__ import annotations

import math
import os
import select
import sys
from typing import TextIO

import numpy as np

from sshc._validate import FloatArray
from sshc.runtime.protocols import PacketCounts

__all__ = [
    "KEYS",
    "KeyboardSource",
    "ScriptedSource",
    "grasp_open_profile",
    "key_velocity",
    "read_profile_csv",
]


def grasp_open_profile(
    n_controls: int,
    dt: float,
    *,
    rest_s: float = 0.2,
    close_rate: float = 0.5,
    close_to: float = 0.8,
    grip_rate: float = 0.05,
    grip_until_s: float = 5.0,
    open_s: float = 2.5,
) -> FloatArray:
    """Rest, close dimension 0 at ``close_rate`` up to ``close_to``, grip at ``grip_rate`` until
    ``grip_until_s``, then open at ``-close_rate`` for ``open_s``; ``(T, n_controls)``.

    Up to ``grip_until_s`` this is the grasp scenario of :mod:`sshc.scenarios.hands` on a map
    whose closing path is ``e_0``.
    """
    t = np.arange(round((grip_until_s + open_s) / dt)) * dt
    v = np.zeros((t.size, n_controls))
    close_end = rest_s + close_to / close_rate
    v[(t >= rest_s - 1e-9) & (t < close_end - 1e-9), 0] = close_rate
    v[(t >= close_end - 1e-9) & (t < grip_until_s - 1e-9), 0] = grip_rate
    v[t >= grip_until_s - 1e-9, 0] = -close_rate
    return v


def read_profile_csv(path: str | os.PathLike[str], n_controls: int, dt: float) -> FloatArray:
    """A CSV profile sampled at ``k dt``, ``(T, n_controls)``; ``ValueError`` naming the file."""
    where = os.fspath(path)
    try:
        data = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    except (OSError, ValueError) as exc:
        raise ValueError(f"{where}: not a readable profile CSV ({exc})") from None
    if data.shape[1] != n_controls + 1:
        raise ValueError(f"{where}: {data.shape[1]} columns, expected t and {n_controls} velocities")
    if not np.all(np.isfinite(data)) or np.any(np.diff(data[:, 0]) <= 0):
        raise ValueError(f"{where}: values must be finite and times increasing")
    t = np.arange(math.floor(data[-1, 0] / dt + 1e-9) + 1) * dt
    idx = np.clip(np.searchsorted(data[:, 0], t + 1e-9, side="right") - 1, 0, None)
    return data[idx, 1:].copy()


class ScriptedSource:
    """Plays ``profile`` ``(T, M)`` one row per :meth:`read`; zeros after the end."""

    def __init__(self, profile: FloatArray) -> None:
        p = np.asarray(profile, dtype=np.float64)
        if p.ndim != 2 or p.shape[0] < 1 or not np.all(np.isfinite(p)):
            raise ValueError("profile: expected a finite (T, M) array with T >= 1")
        self.profile = p
        self.n_controls = int(p.shape[1])
        self.counts = PacketCounts()
        self.k = 0

    @property
    def done(self) -> bool:
        return self.k >= self.profile.shape[0]

    def read(self, now: float) -> FloatArray:
        self.counts.received += 1
        self.counts.accepted += 1
        row = self.profile[self.k] if self.k < self.profile.shape[0] else np.zeros(self.n_controls)
        self.k += 1
        return row.copy()

    def close(self) -> None:
        pass


#: Key pairs (more, less) for control dimensions 0, 1, 2, ...; space stops.
KEYS: tuple[tuple[str, str], ...] = (("q", "a"), ("w", "s"), ("e", "d"), ("r", "f"), ("t", "g"), ("y", "h"))


def key_velocity(key: str, n_controls: int, speed: float) -> FloatArray | None:
    """The velocity ``(M,)`` a key asks for: ``+-speed`` on one dimension, zeros for space; None
    for any other key."""
    v = np.zeros(n_controls)
    if key == " ":
        return v
    for m, (up, down) in enumerate(KEYS[:n_controls]):
        if key in (up, up.upper()):
            v[m] = speed
            return v
        if key in (down, down.upper()):
            v[m] = -speed
            return v
    return None


class KeyboardSource:
    """Velocity from held keys (see :data:`KEYS`) on a terminal; a key acts for ``hold_s`` after
    each press (the terminal's auto-repeat keeps it up while held)."""

    def __init__(
        self, n_controls: int, *, speed: float = 0.5, hold_s: float = 0.6, stream: TextIO | None = None
    ):
        self.n_controls = int(n_controls)
        self.speed = float(speed)
        self.hold_s = float(hold_s)
        self.stream = sys.stdin if stream is None else stream
        if not self.stream.isatty():
            raise ValueError("source.kind = 'keyboard': standard input is not a terminal")
        import termios
        import tty

        self._fd = self.stream.fileno()
        self._saved = termios.tcgetattr(self._fd)
        tty.setcbreak(self._fd)
        self.counts = PacketCounts()
        self._v = np.zeros(self.n_controls)
        self._at = -math.inf

    def read(self, now: float) -> FloatArray:
        while select.select([self._fd], [], [], 0.0)[0]:
            key = os.read(self._fd, 1).decode("utf-8", "replace")
            self.counts.received += 1
            v = key_velocity(key, self.n_controls, self.speed)
            if v is None:
                self.counts.drop("key")
                continue
            self.counts.accepted += 1
            self._v, self._at = np.asarray(v, dtype=np.float64), now
        return self._v.copy() if now - self._at <= self.hold_s else np.zeros(self.n_controls)

    def close(self) -> None:
        import termios

        termios.tcsetattr(self._fd, termios.TCSADRAIN, self._saved)
