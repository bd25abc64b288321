"""Per-tick timing of the real-time loop: latency, jitter, overruns, and their summary.

A tick starts at its deadline ``t_k = t_0 + k / rate`` (absolute, so sleeps never accumulate
drift). Per tick the loop records

* ``latency``: from the first read to the end of the send, s;
* ``jitter``: how late the tick woke, ``start - deadline``, s (>= 0 up to the clock's noise);
* an overrun when the tick ended after the next deadline; the ticks whose deadlines passed
  meanwhile are skipped (``missed``), and the schedule resumes on the same grid.

:class:`TickStats` keeps the newest ``capacity`` ticks in preallocated rings (memory is flat
however long the session runs) and whole-session maxima and counts.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from sshc._validate import FloatArray

__all__ = ["LiveTiming", "TickStats", "TimingSummary", "next_deadline", "summarise"]


class TimingSummary(NamedTuple):
    """Loop timing over a session; times in seconds, percentiles over the newest ``window`` ticks."""

    ticks: int
    window: int
    rate_hz: float
    latency_p50: float
    latency_p99: float
    latency_max: float
    jitter_p50: float
    jitter_p99: float
    jitter_max: float
    overruns: int
    missed: int

    def as_dict(self) -> dict[str, float]:
        return {k: float(v) for k, v in self._asdict().items()}

    def table_row(self) -> str:
        """One line: rate, latency and jitter p50/p99/max in ms, overruns and missed ticks."""
        ms = 1e3
        return (
            f"{self.rate_hz:8.1f} Hz  latency p50 {self.latency_p50 * ms:7.3f}"
            f" p99 {self.latency_p99 * ms:7.3f} max {self.latency_max * ms:7.3f} ms"
            f"  jitter p50 {self.jitter_p50 * ms:7.3f}"
            f" p99 {self.jitter_p99 * ms:7.3f} max {self.jitter_max * ms:7.3f} ms"
            f"  overruns {self.overruns}  missed {self.missed}"
        )


class LiveTiming(NamedTuple):
    """What the live status line shows: the session's rate, a latency p99 (s), the overruns."""

    rate_hz: float
    latency_p99: float
    overruns: int


def next_deadline(t0: float, period: float, k: int, now: float) -> tuple[int, float]:
    """The first tick index ``j > k`` whose deadline ``t0 + j period`` is not yet past at ``now``.

    Returns ``(j, deadline)``; ``j - k - 1`` ticks were missed (0 when on time).
    """
    j = k + 1
    deadline = t0 + j * period
    if deadline < now:
        j = max(j, math.floor((now - t0) / period) + 1)
        deadline = t0 + j * period
    return j, deadline


def summarise(
    latency: FloatArray, jitter: FloatArray, ticks: int, elapsed: float, *, overruns: int = 0, missed: int = 0
) -> TimingSummary:
    """Percentiles of ``latency`` and ``jitter`` (each ``(W,)``, s) and the rate ``ticks / elapsed``."""
    if latency.size == 0:
        nan = float("nan")
        return TimingSummary(ticks, 0, nan, nan, nan, nan, nan, nan, nan, overruns, missed)
    lp = np.percentile(latency, [50, 99])
    jp = np.percentile(jitter, [50, 99])
    return TimingSummary(
        ticks=ticks,
        window=int(latency.size),
        rate_hz=ticks / elapsed if elapsed > 0 else float("nan"),
        latency_p50=float(lp[0]),
        latency_p99=float(lp[1]),
        latency_max=float(latency.max()),
        jitter_p50=float(jp[0]),
        jitter_p99=float(jp[1]),
        jitter_max=float(jitter.max()),
        overruns=overruns,
        missed=missed,
    )


class TickStats:
    """Rings of the newest ``capacity`` ticks' latency and jitter, and session-wide maxima/counts."""

    def __init__(self, capacity: int = 1 << 17) -> None:
        if capacity < 1:
            raise ValueError(f"capacity: must be >= 1, got {capacity}")
        self.capacity = int(capacity)
        self._latency = np.zeros(self.capacity)
        self._jitter = np.zeros(self.capacity)
        self.ticks = 0
        self.overruns = 0
        self.missed = 0
        self.latency_max = 0.0
        self.jitter_max = 0.0
        self.started: float | None = None
        self.last: float | None = None

    def add(self, start: float, latency: float, jitter: float, *, overrun: bool, missed: int) -> None:
        """Record one tick that woke at ``start`` (s, monotonic)."""
        i = self.ticks % self.capacity
        self._latency[i] = latency
        self._jitter[i] = jitter
        self.ticks += 1
        self.overruns += int(overrun)
        self.missed += int(missed)
        self.latency_max = max(self.latency_max, latency)
        self.jitter_max = max(self.jitter_max, jitter)
        if self.started is None:
            self.started = start
        self.last = start

    def window(self) -> tuple[FloatArray, FloatArray]:
        """The stored ticks' latency and jitter, each ``(W,)`` with ``W = min(ticks, capacity)``."""
        w = min(self.ticks, self.capacity)
        return self._latency[:w].copy(), self._jitter[:w].copy()

    def _elapsed(self, period: float) -> float:
        return 0.0 if self.started is None or self.last is None else self.last - self.started + period

    def newest_latency(self, n: int | None = None) -> FloatArray:
        """The newest ``n`` stored latencies (None: all stored), a view where the ring allows."""
        w = min(self.ticks, self.capacity)
        n = w if n is None else max(0, min(int(n), w))
        i = self.ticks % self.capacity if self.ticks >= self.capacity else w
        if n <= i:
            return self._latency[i - n : i]
        return np.concatenate([self._latency[self.capacity - (n - i) :], self._latency[:i]])

    def live(self, period: float, newest: int | None = None) -> LiveTiming:
        """The rate so far, the latency p99 over the ``newest`` ticks (None: all stored), the
        overruns; without copying the rings (the status line's, cheap at any session length)."""
        lat = self.newest_latency(newest)
        elapsed = self._elapsed(period)
        rate = self.ticks / elapsed if elapsed > 0 else float("nan")
        p99 = float(np.percentile(lat, 99)) if lat.size else float("nan")
        return LiveTiming(rate, p99, self.overruns)

    def summary(self, period: float) -> TimingSummary:
        """The session so far (rate over the span of tick starts, one period added per tick)."""
        lat, jit = self.window()
        elapsed = self._elapsed(period)
        s = summarise(lat, jit, self.ticks, elapsed, overruns=self.overruns, missed=self.missed)
        return s._replace(latency_max=self.latency_max, jitter_max=self.jitter_max) if self.ticks else s
