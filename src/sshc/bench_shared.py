"""Batched throughput when the members are Monte Carlo trials of one controller.

:mod:`sshc.bench` times batches whose members each have their own ``Q`` (a tuning sweep), so that
every member needs its own covariance. The trials of one controller (same ``Q``, ``R`` and
start, different seeds and noise) are the other common batch: with a linear map their covariance
recursion does not depend on the data, and :mod:`sshc.estimation.batched` keeps one covariance and
gain for all of them (:mod:`sshc.estimation.batched_shared`), leaving a few matrix products per step
for the members' means. This module times that case against looping the single default step over
the same members, interleaved, after checking that both give the same states.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from sshc.bench import BATCH_BLOCK, SIZES, _interleaved, make_params
from sshc.estimation.batched import BatchedParams, batched_initial_state, batched_step, unstack_state
from sshc.estimation.ekf import initial_state
from sshc.estimation.fast import fast_sshc_step

__all__ = ["bench_shared_batches", "format_shared_table"]

#: Largest difference allowed between the batched and the looped states before timing.
AGREEMENT_TOL = 1e-9


def _one(size: int, reps: int, seed: int) -> dict[str, float]:
    m, n, d_f, d_c = SIZES["paper"]
    rng = np.random.default_rng(seed + size)
    params = make_params(m, n, d_f, d_c, rng)
    bparams = BatchedParams((params,) * size)
    total = reps + 3
    feedback = params.synergy.evaluate_batch(rng.uniform(-0.5, 0.5, size=(total * size, m)))
    feedback = feedback.reshape(total, size, n) + rng.normal(scale=0.03, size=(total, size, n))
    command = rng.normal(scale=0.3, size=(total, size, m))
    bstate = batched_initial_state(bparams, np.zeros((size, m)))
    if bstate.groups is None or bstate.P.shape[0] != 1:
        raise RuntimeError("bench_shared: the members were expected to share one covariance")
    singles = [initial_state(params, np.zeros(m)) for _ in range(size)]

    # Agreement first: a few steps of both from the same start.
    check_b, check_s = bstate, list(singles)
    for i in range(3):
        check_b, _ = batched_step(bparams, check_b, feedback[i], command[i])
        check_s = [fast_sshc_step(params, s, feedback[i, b], command[i, b])[0] for b, s in enumerate(check_s)]
    worst = max(
        float(np.max(np.abs(unstack_state(check_b, b).belief.x - s.belief.x))) for b, s in enumerate(check_s)
    )
    if worst > AGREEMENT_TOL:
        raise RuntimeError(f"bench_shared: batched and looped states differ by {worst:.3e}")

    holder: dict[str, Any] = {"batched": bstate, "loop": singles}

    def batched(i: int) -> None:
        holder["batched"], _ = batched_step(bparams, holder["batched"], feedback[i], command[i])

    def loop(i: int) -> None:
        fb, cmd = feedback[i], command[i]
        holder["loop"] = [fast_sshc_step(params, s, fb[b], cmd[b])[0] for b, s in enumerate(holder["loop"])]

    times = _interleaved({"batched": batched, "loop": loop}, reps, 3, block=BATCH_BLOCK)
    t_batched = float(np.median(times["batched"]))
    t_loop = float(np.median(times["loop"]))
    return {
        "batched_call_us_p50": t_batched,
        "batched_us_per_controller": t_batched / size,
        "loop_us_per_controller": t_loop / size,
        "controller_steps_per_s": size / t_batched * 1e6,
        "speedup_vs_loop": t_loop / t_batched,
        "max_abs_diff": worst,
    }


def bench_shared_batches(
    batch_sizes: tuple[int, ...] = (1, 100, 1000), reps: int = 30, seed: int = 20240521
) -> dict[str, Any]:
    """``{"size": "paper", "by_batch": {B: {...}}}`` for members sharing one filter's parameters.

    Per B: the batched call's median time, microseconds per controller-step batched and looped,
    controller-steps per second and the speedup over the loop. BLAS threads are the caller's
    concern (:func:`sshc.bench.run_benchmark` pins them to one).
    """
    return {"size": "paper", "by_batch": {str(b): _one(b, reps, seed) for b in batch_sizes}}


def format_shared_table(shared: dict[str, Any]) -> str:
    """The shared-parameter batch section of the benchmark table."""
    lines = [
        f"batched step at size {shared['size']!r}, members sharing one filter's parameters"
        " (Monte Carlo trials)",
        f"{'B':>6} | {'call us':>10} {'us/ctrl':>8} {'ctrl-steps/s':>13} | {'loop us/ctrl':>12}"
        f" | {'speedup':>8}",
    ]
    for size, r in shared["by_batch"].items():
        lines.append(
            f"{size:>6} | {r['batched_call_us_p50']:>10.1f} {r['batched_us_per_controller']:>8.2f}"
            f" {r['controller_steps_per_s']:>13,.0f} | {r['loop_us_per_controller']:>12.2f}"
            f" | {r['speedup_vs_loop']:>7.1f}x"
        )
    return "\n".join(lines)
