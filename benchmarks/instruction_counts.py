"""Instructions per step of the default controller and the filter alone, counted by valgrind.

Run from the repository root (needs ``valgrind`` with its headers and a C compiler)::

    PYTHONPATH=src:benchmarks python benchmarks/instruction_counts.py held --size paper --steps 100
    PYTHONPATH=src:benchmarks python benchmarks/instruction_counts.py plain --size paper --steps 1000
    PYTHONPATH=src:benchmarks python benchmarks/instruction_counts.py features --size paper --steps 1000
    PYTHONPATH=src:benchmarks python benchmarks/instruction_counts.py hooks --size paper --steps 200
    PYTHONPATH=src:benchmarks python benchmarks/instruction_counts.py rest --size paper --steps 1000

It runs itself under ``valgrind --tool=callgrind`` with collection off, and switches it on (client
requests, through a small helper compiled on the fly) around the counted steps of each phase,
then prints thousands of instructions per step. ``held``: the phases of
:mod:`held_step_cost` (motion, rest, the holds, no feedback), 50 untimed steps of each before its
counted ones, after a cycle of warm-up. ``plain``: the default controller and the filter alone in
the benchmark's motion and rest streams (seed 1) after 1000 steps of warm-up; ``features``: each
default feature alone on the filter, likewise; ``rest``: the default (with the rest model), the
default with the displacement test at rest in its place (``push_features()``) and the filter alone
in those streams and a quiet rest (zero command, the hand at rest
where the controllers start: nothing for a push test to find); ``hooks``: the default controller
in both streams, each of its feature hooks and the kernel's fused step counted on its own, one
after the other over blocks of ``--steps`` steps (so each on other steps of the same stream),
beside the whole step (which then includes the wrappers that switch the counting, about 1.5
thousand per part; ``plain`` counts the step without them). Counts are deterministic (string
hashing fixed): the same code and streams give the same figures on a busy machine.
"""

from __future__ import annotations

import argparse
import ctypes
import glob
import os
import subprocess
import sys
import tempfile
from typing import Any

import numpy as np

HELPER = r"""
#include <valgrind/callgrind.h>
void counted_start(void) { CALLGRIND_ZERO_STATS; CALLGRIND_TOGGLE_COLLECT; }
void counted_stop(const char *name) { CALLGRIND_TOGGLE_COLLECT; CALLGRIND_DUMP_STATS_AT(name); }
void counted_zero(void) { CALLGRIND_ZERO_STATS; }
void counted_dump(const char *name) { CALLGRIND_DUMP_STATS_AT(name); }
void counted_pause(void) { CALLGRIND_TOGGLE_COLLECT; }
void counted_resume(void) { CALLGRIND_TOGGLE_COLLECT; }
"""


def _phases(kind: str, size: str, steps: int, lib: ctypes.CDLL) -> None:
    """Step the controllers, collection on around each phase's ``steps`` counted steps."""
    from held_step_cost import PHASE_STEPS, PHASES, phase_inputs
    from sshc.controllers.base import start_position
    from sshc.controllers.sshc import SSHController
    from sshc.features.sets import push_features
    from sshc_bench.models import Streams, make_controller, make_params, motion_stream, rest_lead, rest_stream
    from sshc_bench.models import _feedback as feedback_of

    params = make_params(size, 0)
    if kind == "held":
        ctl = make_controller(params, default=True)
        feedback, command, _ = phase_inputs(size, 2)
        cycle = PHASE_STEPS * len(PHASES)
        for k in range(cycle):  # a cycle of warm-up
            ctl.step(feedback[k], command[k])
        for i, name in enumerate(PHASES):
            start = cycle + i * PHASE_STEPS
            for k in range(start, start + PHASE_STEPS - steps):
                ctl.step(feedback[k], command[k])
            lib.counted_start()
            for k in range(start + PHASE_STEPS - steps, start + PHASE_STEPS):
                ctl.step(feedback[k], command[k])
            lib.counted_stop(name.encode())
        return
    if kind == "hooks":
        for stream in ("motion", "rest"):
            _hook_phases(params, stream, steps, lib)
        return
    runs: list[tuple[str, dict[str, object]]]
    streams: tuple[str, ...] = ("motion", "rest")
    if kind == "plain":
        runs = [("default", {"default": True}), ("filter alone", {"default": False})]
    elif kind == "rest":
        runs = [("default", {"default": True}), ("displacement test", {"push": True})]
        runs.append(("filter alone", {"default": False}))
        streams = ("motion", "rest", "quiet rest")
    else:
        names = ("fault_handling", "stall_restart", "rest_hold")
        runs = [(name, {"default": True, "only": name}) for name in names]
    for label, kwargs in runs:
        for stream in streams:
            if kwargs.get("push"):
                ctl = SSHController(params, features=push_features())
            else:
                ctl = make_controller(params, **kwargs)  # type: ignore[arg-type]
            rng = np.random.default_rng(1)
            lead = 1000 if stream == "motion" else max(rest_lead(params), 1000)
            if stream == "quiet rest":
                held = np.tile(start_position(params.synergy, None), (lead + steps, 1))
                inputs = Streams(feedback_of(params, held, rng), np.zeros(held.shape))
            else:
                make = motion_stream if stream == "motion" else rest_stream
                inputs = make(params, lead + steps, rng)
            for k in range(lead):
                ctl.step(inputs.feedback[k], inputs.command[k])
            lib.counted_start()
            for k in range(lead, lead + steps):
                ctl.step(inputs.feedback[k], inputs.command[k])
            lib.counted_stop(f"{label}, {stream}".encode())


def _hook_phases(params: object, stream: str, steps: int, lib: ctypes.CDLL) -> None:
    """The default controller in ``stream``: the whole step, then each hook and the fused step
    alone, each over its own block of ``steps`` steps (collection on only inside it)."""
    from sshc_bench.models import make_controller, motion_stream, rest_lead, rest_stream

    ctl = make_controller(params, default=True)  # type: ignore[arg-type]
    batch = ctl.batch
    counted: list[str | None] = [None]

    def counted_part(part: Any, name: str) -> Any:
        def run(*args: Any, **kwargs: Any) -> Any:
            if counted[0] != name:
                return part(*args, **kwargs)
            lib.counted_resume()
            try:
                return part(*args, **kwargs)
            finally:
                lib.counted_pause()

        return run

    names = ["step"]
    for stage, hooks in batch._hooks.items():
        wrapped = []
        for i, hook in hooks:
            name = f"{stage}:{batch.features[i].name}"
            names.append(name)
            wrapped.append((i, counted_part(hook, name)))
        batch._hooks[stage] = tuple(wrapped)
    fused = batch._stages.fused
    if fused is not None:
        names.append("fused step")
        batch._stages = batch._stages._replace(fused=counted_part(fused, "fused step"))
    lead = 1000 if stream == "motion" else max(rest_lead(params), 1000)  # type: ignore[arg-type]
    make = motion_stream if stream == "motion" else rest_stream
    inputs = make(params, lead + steps * len(names), np.random.default_rng(1))  # type: ignore[arg-type]
    for k in range(lead):
        ctl.step(inputs.feedback[k], inputs.command[k])
    k = lead
    for name in names:
        counted[0] = name
        lib.counted_zero()
        for _ in range(steps):
            if name == "step":
                lib.counted_resume()
            ctl.step(inputs.feedback[k], inputs.command[k])
            if name == "step":
                lib.counted_pause()
            k += 1
        lib.counted_dump(f"{stream} {name}".encode())  # collection is off between the parts


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("kind", choices=("held", "plain", "features", "rest", "hooks"))
    parser.add_argument("--size", default="paper")
    parser.add_argument("--steps", type=int, default=100)
    parser.add_argument("--inner", help=argparse.SUPPRESS)  # the helper's path, under valgrind
    args = parser.parse_args()
    if args.inner:
        _phases(args.kind, args.size, args.steps, ctypes.CDLL(args.inner))
        return
    if args.kind == "held" and not 1 <= args.steps <= 150:
        parser.error("--steps: at most the 150 steps of a phase for 'held'")
    with tempfile.TemporaryDirectory() as tmp:
        source, lib = os.path.join(tmp, "counted.c"), os.path.join(tmp, "counted.so")
        with open(source, "w") as f:
            f.write(HELPER)
        subprocess.run(["cc", "-O2", "-shared", "-fPIC", "-o", lib, source], check=True)
        out = os.path.join(tmp, "callgrind.out")
        command = [
            "valgrind", "--tool=callgrind", "--collect-atstart=no", f"--callgrind-out-file={out}",
            os.path.realpath(sys.executable), __file__, args.kind, "--size", args.size,
            "--steps", str(args.steps), "--inner", lib,
        ]  # fmt: skip
        env = os.environ | {"PYTHONHASHSEED": "0"}  # the same dictionaries' layouts in every run
        subprocess.run(command, check=True, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        print(f"{args.kind}, {args.size}: thousands of instructions per step over {args.steps} steps")
        for path in sorted(glob.glob(out + ".*"), key=lambda p: int(p.rsplit(".", 1)[1])):
            with open(path) as f:
                text = f.read().splitlines()
            name = next(line for line in text if line.startswith("desc: Trigger")).split(": ")[-1]
            total = next(line for line in text if line.startswith(("summary:", "totals:"))).split()[1]
            print(f"{name:>32}: {int(total) / args.steps / 1000:8.1f}")


if __name__ == "__main__":
    main()
