"""The whole benchmark: every size, the growth with the state size, the batches; one JSON-able dict.

Usage::

    from sshc_bench.run import run_benchmark
    from sshc_bench.report import format_table
    print(format_table(run_benchmark(quick=True)))
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from sshc_bench.batched import bench_batches
from sshc_bench.models import SIZES, describe_inputs
from sshc_bench.single import IMPLEMENTATIONS, bench_size
from sshc_bench.timing import machine_info

__all__ = [
    "BATCH_SIZES",
    "DEFAULT_SEED",
    "GROWTH_SIZES",
    "QUICK_BATCH_SIZES",
    "growth_exponents",
    "run_benchmark",
]

#: Batch sizes of the full run, and of ``quick`` (smaller, so that it takes seconds).
BATCH_SIZES: tuple[int, ...] = (100, 1000)
QUICK_BATCH_SIZES: tuple[int, ...] = (10, 100)
#: The sizes over which the growth of the cost with the state size n is fitted (only d_c varies).
GROWTH_SIZES: tuple[str, ...] = ("delay_dc3", "delay_dc10", "delay_dc25", "delay_dc50")
#: (steps, warm-up, batch repetitions) of the full and the quick run. The full warm-up lets the
#: covariance of a fixed-noise model settle (about 700 steps from the default initial variance at
#: the paper's size, 14 s at 50 Hz), as it has in a controller that has been running for longer.
FULL_COUNTS = (3000, 1000, 30)
QUICK_COUNTS = (150, 150, 5)


def growth_exponents(
    sizes: dict[str, dict[str, Any]], names: tuple[str, ...] = GROWTH_SIZES
) -> dict[str, Any]:
    """Least-squares slope of ``log(us p50)`` against ``log(n)`` for each implementation.

    Parameters
    ----------
    sizes : dict
        ``run_benchmark()["sizes"]``.
    names : tuple of str
        The rows to fit (by default the delay sweep, where only ``d_c`` and so ``n`` changes).

    Returns
    -------
    dict
        ``{"sizes": [...], "n": [...], "exponent": {impl: slope}}``: the cost grows like
        ``n ** slope`` over that range; fitted only with at least two rows.
    """
    rows = [sizes[name] for name in names if name in sizes]
    exponents: dict[str, float] = {}
    if len(rows) >= 2:
        log_n = np.log([float(r["n_state"]) for r in rows])
        for impl in IMPLEMENTATIONS:
            key = f"{impl}_us_p50"
            if all(key in r for r in rows):
                exponents[impl] = float(np.polyfit(log_n, np.log([float(r[key]) for r in rows]), 1)[0])
    return {
        "sizes": [name for name in names if name in sizes],
        "n": [int(r["n_state"]) for r in rows],
        "exponent": exponents,
    }


#: The seed of the random maps and the inputs (size ``k`` of a run draws from ``seed + k``).
DEFAULT_SEED = 20240521


def run_benchmark(
    *,
    quick: bool = False,
    sizes: Sequence[str] | None = None,
    batch_sizes: Sequence[int] | None = None,
    seed: int = DEFAULT_SEED,
    breakdown: bool = False,
) -> dict[str, Any]:
    """Time one step of every implementation at every size, and the batches, with BLAS on one thread.

    Parameters
    ----------
    quick : bool
        Few steps (seconds) instead of the full run (minutes).
    sizes : sequence of str, optional
        Keys of :data:`sshc_bench.models.SIZES` (default all).
    batch_sizes : sequence of int, optional
        The B of the batch section (default :data:`BATCH_SIZES`, or :data:`QUICK_BATCH_SIZES`
        when ``quick``); empty leaves the section out.
    seed : int
        Seed of the random maps and the inputs.
    breakdown : bool
        Also time each default feature alone on the filter (in motion and at rest).

    Returns
    -------
    dict
        JSON-able: ``{"machine", "config", "sizes": {name: row}, "growth", "batched"}``; rows are
        :func:`sshc_bench.single.bench_size`'s, ``growth`` is :func:`growth_exponents`, ``batched``
        :func:`sshc_bench.batched.bench_batches` (absent when ``batch_sizes`` is empty).

    Raises
    ------
    ValueError
        For an unknown size or a batch size below 1 (before anything runs).
    RuntimeError
        If implementations that must agree differ by more than 1e-9.
    """
    from threadpoolctl import threadpool_info, threadpool_limits  # the benchmark's optional dependency

    names = list(SIZES) if sizes is None else list(sizes)
    for name in names:
        if name not in SIZES:
            raise ValueError(f"sizes: unknown size {name!r}; choose from {', '.join(SIZES)}")
    batches = (
        tuple(QUICK_BATCH_SIZES if quick else BATCH_SIZES) if batch_sizes is None else tuple(batch_sizes)
    )
    for size in batches:
        if isinstance(size, bool) or not isinstance(size, (int, np.integer)) or size < 1:
            raise ValueError(f"batch_sizes: expected integers >= 1, got {size!r}")
    steps, warmup, reps = QUICK_COUNTS if quick else FULL_COUNTS
    with threadpool_limits(limits=1):
        blas = threadpool_info()
        rows = {
            name: bench_size(name, steps=steps, warmup=warmup, seed=seed + k, breakdown=breakdown)
            for k, name in enumerate(names)
        }
        batched = bench_batches(batches, reps, seed) if batches else None
    result: dict[str, Any] = {
        "machine": machine_info(blas),
        "config": {
            "quick": quick,
            "breakdown": breakdown,
            "steps": steps,
            "warmup": warmup,
            "batch_reps": reps,
            "batch_sizes": list(batches),
            "transition": "shift",
            "seed": seed,
            "inputs": describe_inputs(),
        },
        "sizes": rows,
        "growth": growth_exponents(rows),
    }
    if batched is not None:
        result["batched"] = batched
    return result
