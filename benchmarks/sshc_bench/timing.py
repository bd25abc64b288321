"""How the benchmark measures: interleaved per-call wall times, their percentiles, the machine.

Every implementation is called as a user calls it, one step per call, in one process with BLAS
pinned to one thread (the caller's ``threadpoolctl`` limit), after warm-up, with the
implementations interleaved (the order rotates every turn) so that machine load and frequency drift
hit them alike. The garbage collector is off while timing so that no implementation is charged for
a collection of another's garbage.
"""

from __future__ import annotations

import gc
import os
import platform
import sys
import time
from collections.abc import Callable, Mapping
from typing import Any

import numpy as np

from sshc._validate import FloatArray

__all__ = ["interleaved", "machine_info", "percentiles"]


def interleaved(
    steppers: Mapping[str, Callable[[int], object]], steps: int, warmup: int, *, block: int = 1
) -> dict[str, FloatArray]:
    """Per-call wall times in microseconds, ``{name: (steps,)}``.

    Parameters
    ----------
    steppers : mapping of str to callable
        ``stepper(i)`` runs step ``i`` of one implementation (its inputs of sample ``i``).
    steps, warmup : int
        Timed steps, and untimed steps before them (samples ``0 .. warmup - 1``; the timed ones
        are ``warmup .. warmup + steps - 1``).
    block : int
        Consecutive steps of one implementation per turn: 1 alternates every step (single
        controllers); the batch benchmarks use longer blocks so that a batched call is not always
        timed right after a loop over B controllers has evicted its arrays from the caches.
    """
    names = list(steppers)
    for i in range(warmup):
        for name in names:
            steppers[name](i)
    times: dict[str, FloatArray] = {name: np.empty(steps) for name in names}
    clock = time.perf_counter_ns
    gc.collect()
    was_enabled = gc.isenabled()
    gc.disable()
    try:
        for turn, start in enumerate(range(0, steps, block)):
            stop = min(start + block, steps)
            for j in range(len(names)):
                name = names[(turn + j) % len(names)]
                call, row = steppers[name], times[name]
                for i in range(start, stop):
                    t0 = clock()
                    call(warmup + i)
                    row[i] = (clock() - t0) * 1e-3
    finally:
        if was_enabled:
            gc.enable()
    return times


def percentiles(times: FloatArray) -> tuple[float, float]:
    """``(p50, p99)`` of per-call times."""
    return float(np.median(times)), float(np.percentile(times, 99))


def machine_info(blas: list[dict[str, Any]]) -> dict[str, Any]:
    """Platform, versions, CPU count, load average and the BLAS libraries (their threads while timing)."""
    import scipy

    try:
        import filterpy

        filterpy_version = str(filterpy.__version__)
    except ImportError:  # pragma: no cover - the benchmark needs filterpy anyway
        filterpy_version = "missing"
    load = os.getloadavg() if hasattr(os, "getloadavg") else (float("nan"),) * 3
    return {
        "platform": platform.platform(),
        "processor": platform.processor() or platform.machine(),
        "python": sys.version.split()[0],
        "numpy": np.__version__,
        "scipy": scipy.__version__,
        "filterpy": filterpy_version,
        "cpu_count": os.cpu_count(),
        "load_average": [float(v) for v in load],
        "blas": [
            {k: info.get(k) for k in ("internal_api", "version", "num_threads", "threading_layer")}
            for info in blas
        ],
    }
