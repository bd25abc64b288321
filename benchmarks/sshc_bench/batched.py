"""B controllers stepped together against looping the single controller over them.

At the paper's size, B Monte Carlo trials of one controller (the same parameters, each member its
own noisy inputs) are stepped by one :class:`~sshc.controllers.sshc.BatchedSSHC` call and, for
comparison, by a loop over B :class:`~sshc.controllers.sshc.SSHController` objects, interleaved in
blocks of :data:`BATCH_BLOCK` steps. Three cases:

* ``filter``: the paper's filter alone (``features=()``), in motion; on the paper's affine map
  with fixed noise the members share one covariance;
* ``default_motion`` and ``default_rest``: the default features, while commanding a motion and
  at rest (zero command for more than a second before the timed steps).

After timing, the batch and the loop must have given the same joint commands and means (to
:data:`sshc_bench.reference.AGREEMENT_TOL`, else ``RuntimeError``); the largest difference is
recorded.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from sshc.estimation.model import SSHCParams
from sshc_bench.models import (
    make_batch,
    make_controller,
    make_params,
    motion_stream,
    rest_lead,
    rest_position,
    rest_stream,
)
from sshc_bench.reference import AGREEMENT_TOL
from sshc_bench.timing import interleaved, percentiles

__all__ = ["BATCH_BLOCK", "BATCH_CASES", "BATCH_SIZE_NAME", "bench_batches"]

#: Consecutive steps per turn when the batch and the loop are interleaved.
BATCH_BLOCK = 5
#: Untimed steps of each before timing.
BATCH_WARMUP = 3
#: The size the batches are timed at.
BATCH_SIZE_NAME = "paper"
#: case -> (default features?, at rest?)
BATCH_CASES: dict[str, tuple[bool, bool]] = {
    "filter": (False, False),
    "default_motion": (True, False),
    "default_rest": (True, True),
}


def _one(params: SSHCParams, size: int, case: str, reps: int, seed: int) -> dict[str, Any]:
    default, at_rest = BATCH_CASES[case]
    rng = np.random.default_rng(seed)
    lead = rest_lead(params) if at_rest else 0
    total = lead + BATCH_WARMUP + reps
    streams = (rest_stream if at_rest else motion_stream)(params, total, rng, batch=size)
    batch = make_batch(params, size, default=default)
    loop = [make_controller(params, default=default) for _ in range(size)]
    if at_rest:
        start = rest_position(params)
        batch.reset(start)
        for controller in loop:
            controller.reset(start)
    feedback, command = streams.feedback, streams.command
    last: dict[str, Any] = {}

    def batched(i: int) -> None:
        last["batched"] = batch.step(feedback[i], command[i])

    def looped(i: int) -> None:
        fb, cmd = feedback[i], command[i]
        last["loop"] = [c.step(fb[b], cmd[b]) for b, c in enumerate(loop)]

    steppers: dict[str, Callable[[int], object]] = {"batched": batched, "loop": looped}
    for i in range(lead):
        for stepper in steppers.values():
            stepper(i)
    shifted = {name: (lambda i, s=s: s(lead + i)) for name, s in steppers.items()}
    times = interleaved(shifted, reps, BATCH_WARMUP, block=BATCH_BLOCK)
    loop_x = np.stack([c.state.x[0] for c in loop])
    worst = max(
        float(np.max(np.abs(last["batched"] - np.stack(last["loop"])))),
        float(np.max(np.abs(batch.state.x - loop_x))),
    )
    if not worst <= AGREEMENT_TOL:
        raise RuntimeError(
            f"batched {case} at B={size}: the batch and the loop differ by {worst:.3e} > {AGREEMENT_TOL}"
        )
    t_batched, p99_batched = percentiles(times["batched"])
    t_loop, p99_loop = percentiles(times["loop"])
    return {
        "batched_call_us_p50": t_batched,
        "batched_call_us_p99": p99_batched,
        "loop_call_us_p50": t_loop,
        "loop_call_us_p99": p99_loop,
        "batched_us_per_controller": t_batched / size,
        "loop_us_per_controller": t_loop / size,
        "controller_steps_per_s": size / t_batched * 1e6,
        "loop_controller_steps_per_s": size / t_loop * 1e6,
        "speedup_vs_loop": t_loop / t_batched,
        "covariances": int(batch.state.P.shape[0]),
        "max_abs_diff": worst,
    }


def bench_batches(batch_sizes: tuple[int, ...], reps: int, seed: int) -> dict[str, Any]:
    """``{"size": "paper", "by_batch": {str(B): {case: {...}}}}`` for every case of :data:`BATCH_CASES`.

    Per B and case: the batched and the looped call's p50 and p99 (microseconds per call of all B
    members), microseconds per controller-step and controller-steps per second of both, the
    speedup of the batch over the loop, the number of covariances the batch carried at the end,
    and the largest difference between the batch's and the loop's joint commands and means.
    BLAS threads are the caller's concern.

    Raises
    ------
    RuntimeError
        If the batch and the loop differ by more than the tolerance.
    """
    params = make_params(BATCH_SIZE_NAME, seed)
    by_batch: dict[str, Any] = {}
    for size in batch_sizes:
        by_batch[str(size)] = {
            case: _one(params, size, case, reps, seed + 10 * size + k) for k, case in enumerate(BATCH_CASES)
        }
    return {"size": BATCH_SIZE_NAME, "block": BATCH_BLOCK, "reps": reps, "by_batch": by_batch}
