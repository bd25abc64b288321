"""Where the default controller's step goes: each feature hook's share, and the covariance's.

Run from the repository root::

    PYTHONPATH=src:benchmarks python benchmarks/step_parts.py [--size paper] [--steps 3000] [--runs 3]

On the benchmark's motion and rest streams (:mod:`sshc_bench.models`, seed 1, after the same
warm-up as ``sshc bench``), three controllers are stepped interleaved in one process, each step
timed with ``time.perf_counter_ns``:

- the default controller, every hook timed on its own (the hooks' times include the timer's
  own cost, about 0.1 us each);
- the default controller with the gate's verdict left unused (the gate still runs and asks for
  the NIS; no row is ever left out), so that its covariance never leaves the fixed point and
  every step takes the factor memo: what separates it from the default is the covariance's
  recovery after gated joints (unsettled for several hundred steps after each);
- the paper's filter alone.

Per stream it prints the p50 of each, their ratio to the filter alone, each hook's p50 and mean,
and how many steps gated a joint, restarted a stall, or found the covariance outside the memo.
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from sshc.estimation.kernels import structured
from sshc.features.faults import FaultHandling
from sshc_bench.models import make_controller, make_params, motion_stream, rest_lead, rest_stream


def _timed_hooks(controller: Any, spent: dict[str, int]) -> None:
    """Wrap each hook of ``controller``'s batch so that its time is added to ``spent[name]``."""
    batch = controller.batch
    for stage, hooks in batch._hooks.items():
        wrapped = []
        for i, hook in hooks:
            name = f"{stage}:{batch.features[i].name}"

            def timed(*args: Any, _hook: Callable[..., Any] = hook, _name: str = name) -> Any:
                t0 = time.perf_counter_ns()
                out = _hook(*args)
                spent[_name] = spent.get(_name, 0) + time.perf_counter_ns() - t0
                return out

            wrapped.append((i, timed))
        batch._hooks[stage] = tuple(wrapped)


class _Ungated(FaultHandling):
    """The default fault handling with the gate's verdict left unused (see the module docstring)."""

    def gate(self, state: Any, step: Any) -> tuple[Any, None]:
        return super().gate(state, step)[0], None


def run(size: str, stream: str, steps: int) -> dict[str, Any]:
    """One stream's figures (see the module docstring)."""
    from sshc import SSHController
    from sshc.features.sets import default_features

    params = make_params(size, 0)
    lead = 1000 if stream == "motion" else max(rest_lead(params), 1000)
    make = motion_stream if stream == "motion" else rest_stream
    inputs = make(params, lead + steps, np.random.default_rng(1))
    default = make_controller(params, default=True)
    ungated_features = tuple(_Ungated() if f.name == "fault_handling" else f for f in default_features())
    ungated = SSHController(params, features=ungated_features)
    alone = make_controller(params, default=False)
    spent: dict[str, int] = {}
    _timed_hooks(default, spent)
    misses = [0]
    entry = structured._memo_entry

    def counted(*args: Any) -> Any:
        misses[0] += 1
        return entry(*args)

    controllers = {"default": default, "gate unused": ungated, "filter alone": alone}
    for k in range(lead):
        for ctl in controllers.values():
            ctl.step(inputs.feedback[k], inputs.command[k])
    times = {name: np.empty(steps) for name in controllers}
    hooks: list[dict[str, int]] = []
    gated = restarts = default_misses = 0
    for j, k in enumerate(range(lead, lead + steps)):
        for name, ctl in controllers.items():
            spent.clear()
            structured._memo_entry = counted if name == "default" else entry
            before = misses[0]
            t0 = time.perf_counter_ns()
            ctl.step(inputs.feedback[k], inputs.command[k])
            times[name][j] = (time.perf_counter_ns() - t0) / 1e3
            if name == "default":
                hooks.append(dict(spent))
                default_misses += misses[0] > before
                last = ctl.batch.last_step
                gated += last.feedback_used is not None and not last.feedback_used.all()
                restarts += "stall_restarts" in last.diagnostics
    structured._memo_entry = entry
    p50 = {name: float(np.median(t)) for name, t in times.items()}
    names = sorted({n for h in hooks for n in h})
    parts = {}
    for n in names:
        values = np.array([h.get(n, 0) for h in hooks]) / 1e3
        parts[n] = (float(np.median(values)), float(values.mean()))
    return {
        "p50": p50,
        "ratio": {name: p50[name] / p50["filter alone"] for name in p50},
        "hooks": parts,
        "steps": steps,
        "gated": gated,
        "stall_restarts": restarts,
        "memo_misses": default_misses,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--size", default="paper")
    parser.add_argument("--steps", type=int, default=3000)
    parser.add_argument("--runs", type=int, default=3)
    args = parser.parse_args()
    for stream in ("motion", "rest"):
        for r in range(args.runs):
            out = run(args.size, stream, args.steps)
            p50, ratio = out["p50"], out["ratio"]
            cells = ", ".join(f"{n} {p50[n]:.1f} us ({ratio[n]:.2f}x)" for n in p50)
            print(f"{args.size} {stream}, run {r + 1}: p50 {cells}")
            print(
                f"  of {out['steps']} steps: {out['gated']} gated a joint, {out['stall_restarts']} "
                f"restarted a stall, {out['memo_misses']} found the covariance outside the memo"
            )
            if r == args.runs - 1:
                for name, (median, mean) in out["hooks"].items():
                    print(f"  {name:28s} p50 {median:6.1f} us  mean {mean:6.1f} us")


if __name__ == "__main__":
    main()
