"""What one tick of the runtime loop costs, part by part, at a fixed rate (500 Hz by default).

Run from the repository root (it needs ../shared/data for the MPL synergy tables)::

    PYTHONPATH=src:benchmarks python benchmarks/runtime_tick_cost.py [--ticks 20000] [--udp] [--profile]

The session is the benchmark's (:mod:`runtime_latency`): the default controller on the 20-joint
ROC hand, the innovation tracker on, a recording to a temporary file, the status line each
second. Each part is timed with ``time.perf_counter`` around its call (wall clock, median over
the ticks; the wrapper adds well under a microsecond): the command source's and the link's
reads, the controller step, the send, the innovation tracker, the in-process plant, the
controller's counts, the recording. "tick, other" is the rest of :meth:`Runtime.tick`;
"loop" is the schedule's own work per tick (the loop's thread CPU time outside the ticks,
sleeps excluded). ``--udp`` runs the vMPL link and a LibEMG source over loopback with the
simulated vMPL and a sender in other processes. ``--profile`` prints a cProfile of the ticks.
Garbage-collector pauses from the first tick on are reported per generation.
"""

from __future__ import annotations

import argparse
import gc
import os
import subprocess
import tempfile
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from runtime_latency import _config, _profile, udp_session


class Timed:
    """``fn`` with the wall time of each call appended to ``times``."""

    def __init__(self, fn: Callable[..., Any], times: list[float]) -> None:
        self.fn, self.times = fn, times

    def __call__(self, *args: Any, **kwargs: Any) -> Any:
        t0 = time.perf_counter()
        try:
            return self.fn(*args, **kwargs)
        finally:
            self.times.append(time.perf_counter() - t0)


def _wrap(obj: Any, name: str, parts: dict[str, list[float]], label: str) -> None:
    fn = getattr(obj, name, None)
    if fn is not None:
        parts[label] = []
        setattr(obj, name, Timed(fn, parts[label]))


def _session(rate: float, ticks: int, workdir: str, udp: bool) -> tuple[Any, list[subprocess.Popen]]:
    from sshc.runtime.session import build_session
    from sshc.runtime.sources import ScriptedSource

    record = {"recording.path": os.path.join(workdir, "session.csv"), "loop.rate_hz": rate}
    if not udp:
        c = _config(**{"link.kind": "kinematic", **record})
        return build_session(c, source=ScriptedSource(_profile(ticks + 10, rate))), []
    return udp_session(record)


def measure(rate: float, ticks: int, *, udp: bool, profile: bool, loop: dict[str, Any]) -> None:
    from sshc.runtime.loop import status_line

    with tempfile.TemporaryDirectory() as tmp:
        rt, procs = _session(rate, ticks, tmp, udp)
        for name, value in loop.items():  # the schedule's options, where the loop has them
            if hasattr(rt, name):
                setattr(rt, name, value)
        try:
            _measure(rt, rate, ticks, profile, status_line)
        finally:
            rt.shutdown()
            for p in procs:
                p.terminate()
                p.wait(10)


def _measure(rt: Any, rate: float, ticks: int, profile: bool, status_line: Any) -> None:
    parts: dict[str, list[float]] = {}
    _wrap(rt.source, "read", parts, "source read")
    _wrap(rt.link, "read", parts, "link read")
    _wrap(rt.controller, "step", parts, "controller step")
    _wrap(rt.link, "send", parts, "link send")
    if rt.nis is not None:
        _wrap(rt.nis, "observe", parts, "NIS tracker")
    _wrap(rt.link, "advance", parts, "in-process plant")
    _wrap(rt.controller, "summary", parts, "controller counts")
    if rt.recorder is not None:
        _wrap(rt.recorder, "write", parts, "recording")
    tick_wall: list[float] = []
    tick_cpu: list[float] = []
    inner = rt.tick

    def tick(**kwargs: Any) -> Any:
        c0, t0 = time.thread_time(), time.perf_counter()
        try:
            return inner(**kwargs)
        finally:
            tick_wall.append(time.perf_counter() - t0)
            tick_cpu.append(time.thread_time() - c0)

    rt.tick = tick
    statuses: list[float] = []

    def status(line: str) -> None:
        statuses.append(time.perf_counter())

    pauses: dict[int, list[float]] = {0: [], 1: [], 2: []}
    started: list[float] = [0.0]

    def on_gc(phase: str, info: dict[str, int]) -> None:
        if not tick_wall:  # before the first tick (the loop's own start-up collection)
            return
        if phase == "start":
            started[0] = time.perf_counter()
        else:
            pauses[info["generation"]].append(time.perf_counter() - started[0])

    prof = None
    if profile:
        import cProfile

        prof = cProfile.Profile()
        prof.enable()
    gc.callbacks.append(on_gc)
    cpu0 = time.thread_time()
    summary = rt.run(max_ticks=ticks, status=status, status_interval_s=1.0)
    cpu = time.thread_time() - cpu0
    gc.callbacks.remove(on_gc)
    if prof is not None:
        prof.disable()
    n = len(tick_wall)
    print(f"  {summary.table_row()}")
    print(f"  {'part':24s} {'p50 us':>8s} {'p99 us':>8s} {'max us':>9s}")
    rows = [(k, v) for k, v in parts.items() if v]
    for name, times in rows:
        a = np.asarray(times) * 1e6
        p = np.percentile(a, [50, 99])
        print(f"  {name:24s} {p[0]:8.1f} {p[1]:8.1f} {a.max():9.1f}")
    wall = np.asarray(tick_wall)
    other = wall.copy()
    for _, times in rows:
        if len(times) == n:
            other -= np.asarray(times)
    p = np.percentile(other * 1e6, [50, 99])
    print(f"  {'tick, other':24s} {p[0]:8.1f} {p[1]:8.1f} {other.max() * 1e6:9.1f}")
    p = np.percentile(wall * 1e6, [50, 99])
    print(f"  {'tick (wall)':24s} {p[0]:8.1f} {p[1]:8.1f} {wall.max() * 1e6:9.1f}")
    c = np.asarray(tick_cpu) * 1e6
    p = np.percentile(c, [50, 99])
    print(f"  {'tick (thread CPU)':24s} {p[0]:8.1f} {p[1]:8.1f} {c.max():9.1f}")
    outside = cpu - float(np.sum(tick_cpu))
    print(f"  {'loop (CPU per tick)':24s} {outside / max(n, 1) * 1e6:8.1f}")
    t0 = time.perf_counter()
    status_line(rt)
    print(f"  status line: {(time.perf_counter() - t0) * 1e6:.0f} us per call ({len(statuses)} calls, 1/s)")
    for gen, times in pauses.items():
        a = np.asarray(times) * 1e6
        if a.size:
            print(f"  gc gen {gen}: {a.size} pauses, p50 {np.median(a):.0f} us, max {a.max():.0f} us")
        else:
            print(f"  gc gen {gen}: no pauses")
    if prof is not None:
        import pstats

        pstats.Stats(prof).sort_stats("tottime").print_stats(30)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--ticks", type=int, default=20_000)
    parser.add_argument("--rate", type=float, default=500.0)
    parser.add_argument("--udp", action="store_true", help="also over loopback UDP")
    parser.add_argument("--profile", action="store_true", help="print a cProfile of the ticks")
    parser.add_argument("--spin-s", type=float, default=None, help="the loop's spin before a deadline, s")
    parser.add_argument("--gc", choices=("freeze", "plain"), default=None, help="the loop's collector")
    args = parser.parse_args(argv)
    loop: dict[str, Any] = {}
    if args.spin_s is not None:
        loop["spin_s"] = args.spin_s
    if args.gc is not None:
        loop["freeze_gc"] = args.gc == "freeze"
    from sshc.runtime.loop import one_blas_thread

    print(f"load average at start: {' '.join(f'{x:.2f}' for x in os.getloadavg())}; {os.cpu_count()} cores")
    with one_blas_thread():
        for udp in (False, True) if args.udp else (False,):
            print(f"\n{'loopback UDP' if udp else 'in process'}, {args.rate:g} Hz, {args.ticks} ticks")
            measure(args.rate, args.ticks, udp=udp, profile=args.profile, loop=loop)
    print(f"\nload average at end: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
