"""What the runtime's innovation diagnostics cost per tick: the NIS tracker beside the controller's step.

Runs the runtime's default controller (the MPL hand's ROC map, every safeguard on) against the
in-process kinematic hand, ticking back to back (no schedule), and times each tick's
``NisTracker.observe()`` (after the send, outside the latency), the controller's step and the
whole tick, in CPU time of the thread and in wall time, at the rate given (the controller's dt
follows it), in rounds with the tracker on and off in turn. On a shared machine the CPU times are
the cost; the wall times add the waits for a core. Prints
p50 / p99 / max in microseconds and the load average, since the figures depend on it.

    PYTHONPATH=src python benchmarks/nis_tick_cost.py [--ticks 5000] [--rate 500]
"""

from __future__ import annotations

import argparse
import os
import time
from pathlib import Path
from typing import Any

import numpy as np

ROC = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "mpl_gen3_roc.xml"


def _session(rate: float, ticks: int) -> Any:
    from sshc.runtime.config import default_config, override
    from sshc.runtime.session import build_session
    from sshc.runtime.sources import ScriptedSource

    c = override(
        default_config(),
        {"synergy.file": str(ROC), "loop.status": False, "link.kind": "kinematic", "loop.rate_hz": rate},
    )
    t = np.arange(ticks)
    profile = (0.3 * np.sin(2 * np.pi * t / 400.0))[:, None]
    return build_session(c, source=ScriptedSource(profile))


def measure(rate: float, ticks: int, tracked: bool) -> dict[str, np.ndarray]:
    rt = _session(rate, ticks)
    step_times, observe_times, tick_times = [], [], []
    step_cpu, observe_cpu, tick_cpu = [], [], []
    controller, tracker = rt.controller, rt.nis
    real_step = controller.step

    def timed_step(fb: Any, cmd: Any) -> Any:
        t0, c0 = time.perf_counter(), time.thread_time()
        out = real_step(fb, cmd)
        step_times.append(time.perf_counter() - t0)
        step_cpu.append(time.thread_time() - c0)
        return out

    controller.step = timed_step
    if tracked and tracker is not None:
        real_observe = tracker.observe

        def timed_observe() -> list[float]:
            t0, c0 = time.perf_counter(), time.thread_time()
            out = real_observe()
            observe_times.append(time.perf_counter() - t0)
            observe_cpu.append(time.thread_time() - c0)
            return out

        tracker.observe = timed_observe
    else:
        rt.nis = None
    for _ in range(ticks):
        t0, c0 = time.perf_counter(), time.thread_time()
        rt.tick()
        tick_times.append(time.perf_counter() - t0)
        tick_cpu.append(time.thread_time() - c0)
    rt.shutdown()
    return {
        "step": np.array(step_times) * 1e6,
        "observe": np.array(observe_times) * 1e6,
        "tick": np.array(tick_times) * 1e6,
        "step_cpu": np.array(step_cpu) * 1e6,
        "observe_cpu": np.array(observe_cpu) * 1e6,
        "tick_cpu": np.array(tick_cpu) * 1e6,
    }


def _row(name: str, us: np.ndarray) -> str:
    if us.size == 0:
        return f"| {name} | - | - | - |"
    return f"| {name} | {np.percentile(us, 50):.1f} | {np.percentile(us, 99):.1f} | {us.max():.1f} |"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--ticks", type=int, default=5000)
    parser.add_argument("--rate", type=float, default=500.0)
    args = parser.parse_args()
    from sshc.runtime.loop import one_blas_thread

    rounds = 5  # tracker on and off in turn, so that a change of load falls on both
    with one_blas_thread():
        measure(args.rate, 200, True)  # warm up: imports, plans, the chi-square quantiles
        runs = [
            measure(args.rate, args.ticks // rounds, tracked)
            for _ in range(rounds)
            for tracked in (True, False)
        ]
    on = {key: np.concatenate([r[key] for r in runs[0::2]]) for key in runs[0]}
    off = {key: np.concatenate([r[key] for r in runs[1::2]]) for key in runs[1]}
    print(f"# {args.ticks} ticks at {args.rate:g} Hz (dt), load average {os.getloadavg()[0]:.2f}")
    print("| microseconds per tick | p50 | p99 | max |")
    print("| --- | --- | --- | --- |")
    for suffix, what in (("_cpu", "CPU"), ("", "wall")):
        print(_row(f"controller step, {what}", on["step" + suffix]))
        print(_row(f"NIS tracker (observe), {what}", on["observe" + suffix]))
        print(_row(f"whole tick, tracker on, {what}", on["tick" + suffix]))
        print(_row(f"whole tick, tracker off, {what}", off["tick" + suffix]))
    share = np.median(on["observe_cpu"]) / np.median(on["step_cpu"])
    extra = np.median(on["tick_cpu"]) - np.median(off["tick_cpu"])
    print(
        f"CPU medians: tracker / step {share:.2f}; tick on - off {extra:.0f} us, "
        f"{extra * args.rate / 1e6:.3f} of a {1e6 / args.rate:.0f} us period"
    )


if __name__ == "__main__":
    main()
