"""Batched throughput when every member has its own noise (a tuning sweep), against the loop.

Part of :mod:`sshc.bench`: B paper-size controllers with per-member ``Q`` (one shared map), each
keeping its own covariance, stepped by :func:`sshc.estimation.batched.batched_step` (and, with
numba, :func:`sshc.estimation.compiled.compiled_batched_step`) against looping the default single
step over the same members; interleaved in blocks of :data:`sshc.bench.BATCH_BLOCK` steps, after
checking that all give the same states. The members that share one filter's parameters are timed
by :mod:`sshc.bench_shared`.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from sshc.bench import BATCH_BLOCK, BATCH_SIZES, SIZES, _interleaved, make_params
from sshc.estimation import compiled
from sshc.estimation.batched import BatchedParams, batched_step, stack_states
from sshc.estimation.ekf import initial_state
from sshc.estimation.fast import fast_sshc_step
from sshc.estimation.model import SSHCParams

__all__ = ["bench_member_batches", "format_member_table"]


def _bench_one_batch(size: int, reps: int, seed: int) -> dict[str, float]:
    """Batched step of ``size`` paper-size controllers vs looping the single fast step over them."""
    m, n, d_f, d_c = SIZES["paper"]
    rng = np.random.default_rng(seed + size)
    base = make_params(m, n, d_f, d_c, rng)
    # Per-member variances, one shared map: what BatchedParams allows.
    members = tuple(
        SSHCParams.from_variances(
            base.synergy,
            q_p=1e-4 * s,
            q_v=1e-2 * s,
            r_f=1e-3,
            r_c=1e-2,
            d_f=d_f,
            d_c=d_c,
            transition=base.transition,
        )
        for s in rng.uniform(0.5, 2.0, size=size)
    )
    bparams = BatchedParams(members)
    total = reps + 3
    feedback = base.synergy.evaluate_batch(rng.uniform(-0.5, 0.5, size=(total * size, m)))
    feedback = feedback.reshape(total, size, n) + rng.normal(scale=0.03, size=(total, size, n))
    command = rng.normal(scale=0.3, size=(total, size, m))
    singles = [initial_state(p, np.zeros(m)) for p in members]
    holder: dict[str, Any] = {"batched": stack_states(singles), "loop": singles}

    def batched(i: int) -> None:
        holder["batched"], _ = batched_step(bparams, holder["batched"], feedback[i], command[i])

    def loop(i: int) -> None:
        fb, cmd = feedback[i], command[i]
        holder["loop"] = [
            fast_sshc_step(p, s, fb[b], cmd[b])[0]
            for b, (p, s) in enumerate(zip(members, holder["loop"], strict=True))
        ]

    steppers: dict[str, Callable[[int], object]] = {"batched": batched, "loop": loop}
    if compiled.NUMBA_AVAILABLE:
        holder["compiled"] = stack_states(singles)
        compiled.compiled_batched_step(bparams, holder["compiled"], feedback[0], command[0])  # compile

        def comp(i: int) -> None:
            holder["compiled"], _ = compiled.compiled_batched_step(
                bparams, holder["compiled"], feedback[i], command[i]
            )

        steppers["compiled"] = comp
    times = _interleaved(steppers, reps, 3, block=BATCH_BLOCK)
    t_batched = float(np.median(times["batched"]))
    t_loop = float(np.median(times["loop"]))
    extra: dict[str, float] = {}
    if "compiled" in times:
        t_comp = float(np.median(times["compiled"]))
        extra = {
            "compiled_call_us_p50": t_comp,
            "compiled_us_per_controller": t_comp / size,
            "compiled_controller_steps_per_s": size / t_comp * 1e6,
            "compiled_speedup_vs_loop": t_loop / t_comp,
        }
    return {
        **extra,
        "batched_call_us_p50": t_batched,
        "loop_call_us_p50": t_loop,
        "batched_us_per_controller": t_batched / size,
        "loop_us_per_controller": t_loop / size,
        "controller_steps_per_s": size / t_batched * 1e6,
        "loop_controller_steps_per_s": size / t_loop * 1e6,
        "speedup_vs_loop": t_loop / t_batched,
    }


def bench_member_batches(
    batch_sizes: tuple[int, ...] = BATCH_SIZES, reps: int = 40, seed: int = 20240521
) -> dict[str, Any]:
    """``{"size": "paper", "by_batch": {B: {...}}}``: members with their own ``Q``, at the paper size.

    Per B: the batched call's median time, microseconds per controller-step batched and looped,
    controller-steps per second, the speedup over the loop and, with numba, the same for the
    compiled batch. BLAS threads are the caller's concern (:func:`sshc.bench.run_benchmark` pins
    them to one).
    """
    return {"size": "paper", "by_batch": {str(b): _bench_one_batch(b, reps, seed) for b in batch_sizes}}


def format_member_table(batched: dict[str, Any]) -> str:
    """The per-member batch section of the benchmark table (``run_benchmark()["batched"]``)."""
    lines: list[str] = []
    lines += [f"batched step at size {batched['size']!r}, each member its own Q, vs the looped step"]
    bhead = (
        f"{'B':>6} | {'call us':>10}{'us/ctrl':>9}{'ctrl-steps/s':>14} | {'loop us/ctrl':>12}"
        f"{'ctrl-steps/s':>14} | {'speedup':>8}"
    )
    b_compiled = all("compiled_us_per_controller" in r for r in batched["by_batch"].values())
    if b_compiled:
        bhead += f" | {'compiled us/ctrl':>16}{'speedup':>9}"
    lines += [bhead, "-" * len(bhead)]
    for size, r in batched["by_batch"].items():
        line = (
            f"{size:>6} | {r['batched_call_us_p50']:>10.1f}{r['batched_us_per_controller']:>9.2f}"
            f"{r['controller_steps_per_s']:>14,.0f} | {r['loop_us_per_controller']:>12.2f}"
            f"{r['loop_controller_steps_per_s']:>14,.0f} | {r['speedup_vs_loop']:>7.2f}x"
        )
        if b_compiled:
            line += f" | {r['compiled_us_per_controller']:>16.2f}{r['compiled_speedup_vs_loop']:>8.2f}x"
        lines.append(line)
    return "\n".join(lines)
