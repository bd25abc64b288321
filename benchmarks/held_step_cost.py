"""What a held step costs beside a step at rest and one in motion, for the default controller.

Run from the repository root::

    PYTHONPATH=src:benchmarks python benchmarks/held_step_cost.py [--cycles 24] [--sizes paper,roc]

A held step is one whose command is stale (NaN: the watchdog holds the hand) and/or whose
feedback is missing. The controller (the project's default, :mod:`sshc_bench.models`) is stepped
through cycles of five phases of 150 steps each, interleaved in one process: motion, rest, a hold
with feedback, a hold without feedback, and rest without feedback. Each step is timed with
``time.perf_counter``; the table gives p50 and p99 per phase in microseconds, over every step of
every cycle (24 cycles: 3600 steps per phase).
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from sshc_bench.models import make_controller, make_params, motion_stream, rest_stream

PHASES = ("motion", "rest", "held", "held, no feedback", "no feedback")
PHASE_STEPS = 150


def phase_inputs(size: str, cycles: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Feedback (T, N), commands (T, M) and each step's phase index (T,) for ``cycles`` cycles."""
    params = make_params(size, 0)
    rng = np.random.default_rng(seed)
    steps = PHASE_STEPS * len(PHASES) * cycles
    moving, resting = motion_stream(params, steps, rng), rest_stream(params, steps, rng)
    phase = (np.arange(steps) // PHASE_STEPS) % len(PHASES)
    feedback = np.where((phase == 0)[:, None], moving.feedback, resting.feedback)
    command = np.where((phase == 0)[:, None], moving.command, resting.command)
    command[(phase == 2) | (phase == 3)] = np.nan
    feedback[(phase == 3) | (phase == 4)] = np.nan
    return feedback, command, phase


def measure(size: str, cycles: int) -> dict[str, tuple[float, float]]:
    """p50 and p99 (us) of the step per phase."""
    ctl = make_controller(make_params(size, 0), default=True)
    feedback, command, phase = phase_inputs(size, cycles)
    for k in range(PHASE_STEPS * len(PHASES)):  # one untimed cycle: imports, memos
        ctl.step(feedback[k], command[k])
    ctl.reset()
    times = np.empty(len(phase))
    clock = time.perf_counter
    for k in range(len(phase)):
        t0 = clock()
        ctl.step(feedback[k], command[k])
        times[k] = clock() - t0
    out = {}
    for i, name in enumerate(PHASES):
        t = times[phase == i] * 1e6
        out[name] = (float(np.percentile(t, 50)), float(np.percentile(t, 99)))
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cycles", type=int, default=24)
    parser.add_argument("--sizes", default="paper,roc")
    args = parser.parse_args()
    print(f"| size | {' | '.join(f'{p} p50 / p99' for p in PHASES)} |")
    print("|---|" + "---|" * len(PHASES))
    for size in args.sizes.split(","):
        row = measure(size, args.cycles)
        cells = " | ".join(f"{row[p][0]:.0f} / {row[p][1]:.0f}" for p in PHASES)
        print(f"| {size} | {cells} |", flush=True)


if __name__ == "__main__":
    main()
