"""The fixed-rate loop: read the newest command and feedback, step the controller, send.

:class:`Runtime` holds one session: :meth:`Runtime.tick` is one controller step (callable on its
own, e.g. by tests), :meth:`Runtime.run` schedules ticks on absolute deadlines
``t_0 + k / rate`` of ``time.perf_counter`` (monotonic); before sleeping until the next deadline
it does the controller's deferred work if it fits (:mod:`sshc.runtime.idle`) and formats the
recording's rows in the time left (:meth:`~sshc.runtime.recording.Recorder.idle`).
Nothing in a tick waits for a peer: sources and links return what has arrived, NaN if nothing
fresh. An exception from a device or the controller is counted and never leaves the loop; the
joint command sent is always finite and within the joint limits (the last safe one if need be).
:meth:`Runtime.shutdown` sends the last safe posture with zero velocity (the command the
controller last produced, repeated) and closes the recording. The innovation diagnostics of a
controller that says what its last step did are tracked per tick (:class:`~sshc.diagnostics.live.NisTracker`).
"""

from __future__ import annotations

import contextlib
import gc
import math
import threading
import time
from collections import Counter
from collections.abc import Callable, Iterator
from typing import Any, NamedTuple

import numpy as np

from sshc._validate import FloatArray
from sshc.diagnostics.live import NIS_COLUMNS, NisTracker
from sshc.runtime.idle import IdleSettler
from sshc.runtime.protocols import CommandSource, HandLink
from sshc.runtime.recording import Recorder
from sshc.runtime.status import format_summary, status_line
from sshc.runtime.timing import TickStats, TimingSummary, next_deadline

__all__ = ["Runtime", "TickRecord", "format_summary", "frozen_gc", "one_blas_thread", "status_line"]

# status_line and format_summary live in sshc.runtime.status; they are importable from here too.

#: How many times the final posture is sent at shutdown (datagrams can be lost).
SHUTDOWN_REPEATS = 3
#: Idle work (formatting the recording's rows) stops this long before the next deadline, s.
IDLE_MARGIN_S = 2e-4
_NO_NIS = [math.nan] * len(NIS_COLUMNS)


def one_blas_thread() -> contextlib.AbstractContextManager[object]:
    """Limit BLAS to one thread while the loop runs (with ``threadpoolctl``, if installed).

    A multi-threaded BLAS on a busy machine makes each small matrix product wait for its
    threads: on a loaded 2-core machine the filter's step went from 0.4 ms to 12 ms.
    """
    try:
        from threadpoolctl import threadpool_limits
    except ImportError:
        return contextlib.nullcontext()
    return threadpool_limits(limits=1)


@contextlib.contextmanager
def frozen_gc() -> Iterator[None]:
    """Move every object tracked so far to the collector's permanent generation
    (:func:`gc.freeze`, no collection: no pause) while the loop runs: the collections the loop's
    garbage triggers then no longer walk the start-up objects (the modules, the configuration,
    the controller); :func:`gc.unfreeze` gives them back afterwards."""
    gc.freeze()
    try:
        yield
    finally:
        gc.unfreeze()


class TickRecord(NamedTuple):
    """What one tick read, sent and saw."""

    command: FloatArray
    feedback: FloatArray
    output: FloatArray
    position: FloatArray
    latency: float
    watchdog: bool
    hold: bool


class Runtime:
    """One session of the loop.

    Parameters
    ----------
    controller
        Has ``reset()``, ``step(feedback (N,), command (M,)) -> (N,)``, ``position`` (M,),
        ``synergy`` and ``summary()``; it is reset here.
    source : CommandSource
    link : HandLink
    rate_hz : float
    recorder : Recorder, optional
    outlet : object with ``push(command, position, latency, watchdog)``, optional
    track_nis : bool
        Track the controller's innovation diagnostics (if it says what its last step did).
    spin_s : float
        Sleep until this long before each deadline, then wait for it on the clock (0: sleep
        until the deadline).
    freeze_gc : bool
        Run the loop with the start-up objects frozen out of the garbage collector
        (:func:`frozen_gc`).
    settle_idle : bool
        Do the controller's deferred work in idle time (:class:`~sshc.runtime.idle.IdleSettler`).
    """

    def __init__(
        self,
        controller: Any,
        source: CommandSource,
        link: HandLink,
        *,
        rate_hz: float,
        recorder: Recorder | None = None,
        outlet: Any = None,
        stats_capacity: int = 1 << 17,
        track_nis: bool = True,
        spin_s: float = 0.0,
        freeze_gc: bool = True,
        settle_idle: bool = True,
    ) -> None:
        g = controller.synergy
        if source.n_controls != g.n_controls:
            raise ValueError(
                f"source: gives {source.n_controls} velocities, the synergy space has M={g.n_controls}"
            )
        if link.n_joints != g.n_joints:
            raise ValueError(f"link: has {link.n_joints} joints, the synergy map has N={g.n_joints}")
        if not (math.isfinite(rate_hz) and rate_hz > 0):
            raise ValueError(f"rate_hz: must be finite and > 0, got {rate_hz}")
        if not (math.isfinite(spin_s) and spin_s >= 0):
            raise ValueError(f"spin_s: must be finite and >= 0, got {spin_s}")
        self.controller, self.source, self.link = controller, source, link
        self.period = 1.0 / rate_hz
        self.spin_s, self.freeze_gc = float(spin_s), bool(freeze_gc)
        self._m, self._n = g.n_controls, g.n_joints
        self.recorder, self.outlet = recorder, outlet
        self.stats = TickStats(stats_capacity)
        self.errors: Counter[str] = Counter()
        self.lower, self.upper = g.joint_limits.lower, g.joint_limits.upper
        controller.reset()
        self.last_safe = np.clip(np.asarray(g(controller.position), dtype=np.float64), self.lower, self.upper)
        self._counts = controller.summary()
        self.nis = NisTracker.attach(controller) if track_nis else None
        self.settler = IdleSettler.attach(controller) if settle_idle else None
        self.watchdog_active = False
        self.watchdog_trips = 0
        self.stopped = False
        self.started = time.perf_counter()
        self._last_tick: TickRecord | None = None
        self.n_ticks = 0

    # -- one step ----------------------------------------------------------------------------
    def _read(self, device: CommandSource | HandLink, now: float, size: int, key: str) -> FloatArray:
        try:
            value = np.asarray(device.read(now), dtype=np.float64)
            if value.shape != (size,):
                raise ValueError(f"{key} returned shape {value.shape}")
            return value
        except Exception:
            self.errors[key] += 1
            return np.full(size, math.nan)

    def tick(self, *, jitter: float = 0.0, overrun_check: float | None = None) -> TickRecord:
        """One controller step now; the joint command sent is finite and within the limits."""
        t0 = time.perf_counter()
        command = self._read(self.source, t0, self._m, "source")
        feedback = self._read(self.link, t0, self._n, "link")
        stepped = False
        try:
            out = np.asarray(self.controller.step(feedback, command), dtype=np.float64)
            stepped = True
            if out.shape != (self._n,) or not np.isfinite(out).all():
                raise FloatingPointError("controller output not finite")
            out = np.clip(out, self.lower, self.upper)
            self.last_safe = out
        except Exception:
            self.errors["controller"] += 1
            out = self.last_safe
        try:
            self.link.send(out)
        except Exception:
            self.errors["send"] += 1
        t1 = time.perf_counter()
        latency = t1 - t0
        nis = _NO_NIS
        if stepped and self.nis is not None:  # after the send, outside the latency
            try:
                nis = self.nis.observe()
            except Exception:
                self.errors["nis"] += 1
        advance = getattr(self.link, "advance", None)
        if advance is not None:  # an in-process plant steps here, outside the latency
            try:
                advance()
            except Exception:
                self.errors["plant"] += 1
        counts, before = self.controller.summary(), self._counts
        watchdog = counts.get("watchdog_steps", 0) > before.get("watchdog_steps", 0)
        hold = counts.get("hold_steps", 0) > before.get("hold_steps", 0)
        if watchdog and not self.watchdog_active:
            self.watchdog_trips += 1
        self.watchdog_active = watchdog
        position = np.asarray(self.controller.position, dtype=np.float64)
        record = TickRecord(command, feedback, out, position, latency, watchdog, hold)
        if self.recorder is not None:
            overrun = overrun_check is not None and t1 > overrun_check
            diag = [
                float(watchdog),
                float(hold),
                counts.get("feedback_missing", 0) - before.get("feedback_missing", 0),
                counts.get("commands_missing", 0) - before.get("commands_missing", 0),
                float(self.source.counts.n_dropped),
                float(self.link.counts.n_dropped),
                *nis,
            ]
            try:
                self.recorder.write(
                    [float(self.n_ticks), t0 - self.started, jitter, latency, float(overrun)],
                    command,
                    feedback,
                    out,
                    position,
                    diag,
                )
            except Exception:
                self.errors["recording"] += 1
        if self.outlet is not None:
            try:
                self.outlet.push(out, position, latency, watchdog)
            except Exception:
                self.errors["outlet"] += 1
        self._counts = counts
        self._last_tick = record
        self.n_ticks += 1
        return record

    # -- the schedule ------------------------------------------------------------------------
    def run(
        self,
        *,
        duration_s: float = 0.0,
        max_ticks: int = 0,
        stop: threading.Event | None = None,
        until: Callable[[], bool] | None = None,
        status: Callable[[str], None] | None = None,
        status_interval_s: float = 1.0,
    ) -> TimingSummary:
        """Tick on deadlines until ``stop`` is set, ``until()`` is true, ``duration_s`` (if > 0)
        has passed or ``max_ticks`` (if > 0) ticks ran; return the timing so far. BLAS runs
        on one thread meanwhile (:func:`one_blas_thread`)."""
        with one_blas_thread(), frozen_gc() if self.freeze_gc else contextlib.nullcontext():
            try:
                return self._run(duration_s, max_ticks, stop, until, status, status_interval_s)
            finally:
                if self.recorder is not None:
                    self.recorder.drain()  # the rows kept for idle time, now

    def _run(
        self,
        duration_s: float,
        max_ticks: int,
        stop: threading.Event | None,
        until: Callable[[], bool] | None,
        status: Callable[[str], None] | None,
        status_interval_s: float,
    ) -> TimingSummary:
        stop = threading.Event() if stop is None else stop
        period, spin, stats = self.period, self.spin_s, self.stats
        clock, sleep = time.perf_counter, time.sleep
        idle = getattr(self.recorder, "idle", None)
        settler = self.settler
        t0 = clock()
        self.started = t0
        k, deadline = 0, t0
        next_status, status_mark = t0 + status_interval_s, 0
        end = t0 + duration_s if duration_s > 0 else math.inf
        while not stop.is_set() and not self.stopped:
            now = clock()
            if deadline > now:
                if settler is not None:  # the controller's deferred work, if it fits
                    try:
                        settler.run(deadline - IDLE_MARGIN_S)
                    except Exception:
                        self.errors["settle"] += 1
                    now = clock()
                if idle is not None:  # the recording's rows, in the time left before the deadline
                    idle(deadline - IDLE_MARGIN_S)
                    now = clock()
                if deadline - now > spin:
                    sleep(deadline - now - spin)
                    now = clock()
                while now < deadline:  # the last ``spin`` seconds on the clock
                    now = clock()
            if now >= end or (until is not None and until()):
                break
            start, jitter = now, now - deadline
            next_due = t0 + (k + 1) * period
            record = self.tick(jitter=jitter, overrun_check=next_due)
            done = clock()
            j, deadline = next_deadline(t0, period, k, done)
            stats.add(start, record.latency, jitter, overrun=done > next_due, missed=j - k - 1)
            k = j
            if max_ticks and stats.ticks >= max_ticks:
                break
            if status is not None and done >= next_status:
                status(status_line(self, newest=stats.ticks - status_mark))
                next_status, status_mark = done + status_interval_s, stats.ticks
        return stats.summary(period)

    def shutdown(self, summary: dict[str, Any] | None = None) -> None:
        """Zero velocity: send the last safe posture (repeated); close the recording and devices."""
        if self.stopped:
            return
        self.stopped = True
        for _ in range(SHUTDOWN_REPEATS):
            try:
                self.link.send(self.last_safe)
            except Exception:
                self.errors["send"] += 1
        if self.recorder is not None:
            self.recorder.close(summary if summary is not None else self.summary())
        for device in (self.source, self.link, self.outlet):
            close = getattr(device, "close", None)
            if close is not None:
                try:
                    close()
                except Exception:
                    self.errors["close"] += 1

    # -- reports -----------------------------------------------------------------------------
    def summary(self) -> dict[str, Any]:
        """Timing, controller counts, packet counts and errors of the session so far."""
        ctrl = self.controller.summary()
        keep = (
            "steps",
            "feedback_missing",
            "feedback_rejected",
            "commands_missing",
            "commands_rejected",
            "watchdog_steps",
            "watchdog_trips",
            "hold_steps",
            "output_faults",
            "estimator_faults",
        )
        devices = {}
        for key, device in (("source", self.source), ("link", self.link)):
            counts: dict[str, int] = device.counts.as_dict()
            endpoint = getattr(device, "endpoint", None)
            drops = endpoint.kernel_drops() if endpoint is not None and not self.stopped else None
            if drops is not None:
                counts["kernel_dropped"] = drops
            devices[key] = counts
        out = {
            "timing": self.stats.summary(self.period).as_dict(),
            "controller": {k: ctrl[k] for k in keep if k in ctrl},
            **devices,
            "watchdog_trips": self.watchdog_trips,
            "errors": dict(self.errors),
        }
        if self.nis is not None:
            out["nis"] = self.nis.summary()
        if self.settler is not None:
            out["idle_settles"] = self.settler.summary()
        return out

    @property
    def last_tick(self) -> TickRecord | None:
        """The last tick's record (None before the first)."""
        return self._last_tick
