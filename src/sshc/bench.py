"""Micro-benchmark of one SSHC step: the structure-aware step, the dense reference and filterpy.

All timings are taken in one process with BLAS pinned to one thread, after warm-up, with the
implementations interleaved step by step (the order rotates every step) so that machine load and
frequency drift hit them alike. Before timing, the implementations are run from the same state on
the same inputs and must agree to 1e-9. When numba is importable (the ``fast`` extra), the optional
compiled step (:mod:`sshc.estimation.compiled`) is timed as one more column, single and batched.

Usage::

    from sshc.bench import run_benchmark, format_table
    print(format_table(run_benchmark()))
"""

from __future__ import annotations

import copy
import gc
import os
import platform
import sys
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from sshc._validate import FloatArray
from sshc.estimation import compiled
from sshc.estimation.ekf import SSHCState, initial_state, joint_command, sshc_step
from sshc.estimation.fast import fast_plan, fast_sshc_step
from sshc.estimation.model import SSHCParams
from sshc.synergy.base import Box, forward_difference_jacobian
from sshc.synergy.linear import LinearSynergy

__all__ = [
    "BATCH_SIZES",
    "GROWTH_SIZES",
    "SIZES",
    "format_table",
    "growth_exponents",
    "make_params",
    "run_benchmark",
]

#: name -> (M, N, d_f, d_c)
SIZES: dict[str, tuple[int, int, int, int]] = {
    "paper": (2, 3, 1, 3),
    "mpl": (3, 20, 1, 3),
    "large": (10, 22, 1, 3),
    "delay_dc3": (2, 3, 1, 3),
    "delay_dc10": (2, 3, 1, 10),
    "delay_dc25": (2, 3, 1, 25),
    "delay_dc50": (2, 3, 1, 50),
}
BATCH_SIZES: tuple[int, ...] = (1, 100, 1000)
#: Consecutive steps per turn when batched and looped steps are interleaved (see _interleaved).
BATCH_BLOCK = 5
AGREEMENT_TOL = 1e-9
#: The sizes over which the growth of the cost with the state size n is fitted (only d_c varies).
GROWTH_SIZES: tuple[str, ...] = ("delay_dc3", "delay_dc10", "delay_dc25", "delay_dc50")


def make_params(
    m: int, n: int, d_f: int, d_c: int, rng: np.random.Generator, *, transition: str = "shift"
) -> SSHCParams:
    """SSHC parameters with a random linear synergy ``(N, M)`` and the package's usual variances."""
    synergy = LinearSynergy(
        rng.normal(scale=0.3, size=n),
        rng.normal(scale=0.5, size=(n, m)),
        Box.uniform(m, -1.0, 1.0),
        Box.uniform(n, -3.0, 3.0),
    )
    return SSHCParams.from_variances(
        synergy,
        q_p=1e-4,
        q_v=1e-2,
        r_f=1e-3,
        r_c=1e-2,
        d_f=d_f,
        d_c=d_c,
        transition=transition,
    )


def _inputs(params: SSHCParams, steps: int, rng: np.random.Generator) -> tuple[FloatArray, FloatArray]:
    """A plausible input stream: feedback near G of a wandering position, smooth-ish commands."""
    m, n = params.n_controls, params.n_joints
    command = 0.5 * np.sin(np.linspace(0.0, 20.0, steps))[:, None] + rng.normal(scale=0.2, size=(steps, m))
    position = np.clip(np.cumsum(command * params.dt, axis=0), -1.0, 1.0)
    feedback = params.synergy.evaluate_batch(position) + rng.normal(scale=0.03, size=(steps, n))
    return feedback, command


class _FilterpyRunner:
    """filterpy's ExtendedKalmanFilter on the SSHC model (column vectors), plus the SSHC's I/O."""

    def __init__(self, params: SSHCParams, state: SSHCState) -> None:
        from filterpy.kalman import ExtendedKalmanFilter  # lazily: only the benchmark needs it

        m, n = params.n_controls, params.n_joints
        self.params = params
        self.ekf = ExtendedKalmanFilter(dim_x=params.n_state, dim_z=params.n_measurement)
        self.ekf.F = params.F.copy()
        self.ekf.Q = params.Q.copy()
        self.ekf.R = params.R.copy()
        self.ekf.x = state.belief.x[:, None].copy()
        self.ekf.P = state.belief.P.copy()
        self.commands = state.commands.copy()
        self._h = np.zeros((params.n_measurement, params.n_state))
        self._h[n:, m:] = np.eye(params.n_state - m)

    def _jacobian(self, x: FloatArray) -> FloatArray:
        g, m = self.params.synergy, self.params.n_controls
        p = x[:m, 0]
        jac = g.jacobian(p)
        if jac is None:
            jac = forward_difference_jacobian(g, p, g(p), self.params.jacobian_step)
        h = self._h.copy()
        h[: self.params.n_joints, :m] = jac
        return h

    def _hx(self, x: FloatArray) -> FloatArray:
        m = self.params.n_controls
        return np.concatenate([self.params.synergy(x[:m, 0]), x[m:, 0]])[:, None]

    def step(self, feedback: FloatArray, command: FloatArray) -> FloatArray:
        self.commands = np.concatenate([self.commands[1:], command[None, :]])
        z = np.concatenate([feedback, self.commands.ravel()])[:, None]
        self.ekf.predict()
        self.ekf.update(z, self._jacobian, self._hx)
        return joint_command(self.params, self.ekf.x[:, 0])


def _check_agreement(params: SSHCParams, feedback: FloatArray, command: FloatArray, steps: int) -> float:
    """Run the implementations side by side; raise if they differ by more than 1e-9."""
    ours = dense = comp = initial_state(params, np.zeros(params.n_controls))
    runner = _FilterpyRunner(params, dense)
    worst = 0.0
    for i in range(steps):
        ours, out_ours = fast_sshc_step(params, ours, feedback[i], command[i])
        dense, out_dense = sshc_step(params, dense, feedback[i], command[i])
        out_fp = runner.step(feedback[i], command[i])
        diffs: tuple[FloatArray, ...] = (
            ours.belief.x - dense.belief.x,
            ours.belief.P - dense.belief.P,
            out_ours - out_dense,
            runner.ekf.x[:, 0] - dense.belief.x,
            runner.ekf.P - dense.belief.P,
            out_fp - out_dense,
        )
        if compiled.NUMBA_AVAILABLE:
            comp, out_comp = compiled.compiled_sshc_step(params, comp, feedback[i], command[i])
            diffs += (comp.belief.x - dense.belief.x, comp.belief.P - dense.belief.P, out_comp - out_dense)
        worst = max(worst, *(float(np.max(np.abs(d))) for d in diffs))
    if worst > AGREEMENT_TOL:
        raise RuntimeError(f"implementations disagree by {worst:.3e} > {AGREEMENT_TOL}")
    return worst


def _interleaved(
    stepper: dict[str, Callable[[int], object]], steps: int, warmup: int, *, block: int = 1
) -> dict[str, FloatArray]:
    """Per-call wall times (microseconds), the implementations interleaved with rotating order.

    Each turn runs ``block`` consecutive steps of one implementation, each timed. ``block = 1``
    alternates every step (the single-step columns: calls of a few microseconds to a millisecond
    each). The batch benchmarks use longer blocks: a batched step right after a thousand looped
    single steps finds its arrays evicted from the caches and runs 3-5x slower than in the
    back-to-back calls of a Monte Carlo run, and the loop, which is its own warm-up, does not have
    that disadvantage.
    """
    names = list(stepper)
    for i in range(warmup):
        for name in names:
            stepper[name](i)
    times: dict[str, FloatArray] = {name: np.empty(steps) for name in names}
    clock = time.perf_counter_ns
    gc.collect()
    was_enabled = gc.isenabled()
    gc.disable()  # a collection inside one timed call would be charged to whichever ran then
    try:
        for start in range(0, steps, block):
            stop = min(start + block, steps)
            for j in range(len(names)):
                name = names[(start // block + j) % len(names)]
                call, row = stepper[name], times[name]
                for i in range(start, stop):
                    t0 = clock()
                    call(warmup + i)
                    row[i] = (clock() - t0) * 1e-3
    finally:
        if was_enabled:
            gc.enable()
    return times


def _bench_size(m: int, n: int, d_f: int, d_c: int, steps: int, warmup: int, seed: int) -> dict[str, Any]:
    rng = np.random.default_rng(seed)
    params = make_params(m, n, d_f, d_c, rng)
    total = steps + warmup
    feedback, command = _inputs(params, total, rng)
    worst = _check_agreement(params, feedback, command, min(50, total))

    # Row views made once, so that no stepper pays for indexing the input arrays in its timing.
    fb_rows, cmd_rows = list(feedback), list(command)
    start = initial_state(params, np.zeros(m))
    states = {"ours": start, "dense": start}
    runner = _FilterpyRunner(params, start)

    def ours(i: int) -> None:
        states["ours"], _ = fast_sshc_step(params, states["ours"], fb_rows[i], cmd_rows[i])

    def dense(i: int) -> None:
        states["dense"], _ = sshc_step(params, states["dense"], fb_rows[i], cmd_rows[i])

    def filterpy(i: int) -> None:
        runner.step(fb_rows[i], cmd_rows[i])

    # The same step on an equal but distinct params object (its own plan and memo), with the memo of
    # the factor of S cleared before every call: the cost of a step whose covariance has changed
    # (before the recursion settles, or with time-varying noise), where "ours" reuses the factor
    # once P has reached its fixed point (sshc.estimation.fast.FactorMemo).
    params_t = copy.copy(params)
    memo_t = fast_plan(params_t).factor_memo
    states["ours_transient"] = start

    def ours_transient(i: int) -> None:
        memo_t.recent = ()
        states["ours_transient"], _ = fast_sshc_step(
            params_t, states["ours_transient"], fb_rows[i], cmd_rows[i]
        )

    steppers: dict[str, Callable[[int], object]] = {
        "ours": ours,
        "dense": dense,
        "filterpy": filterpy,
        "ours_transient": ours_transient,
    }
    if compiled.NUMBA_AVAILABLE:
        states["compiled"] = states["compiled_transient"] = start
        params_ct = copy.copy(params)
        compiled_memo = compiled.factor_memo(params_ct)

        def comp(i: int) -> None:
            states["compiled"], _ = compiled.compiled_sshc_step(
                params, states["compiled"], fb_rows[i], cmd_rows[i]
            )

        def comp_transient(i: int) -> None:
            compiled_memo[:1] = 0.0  # (empty for the kernels without a memo)
            states["compiled_transient"], _ = compiled.compiled_sshc_step(
                params_ct, states["compiled_transient"], fb_rows[i], cmd_rows[i]
            )

        steppers["compiled"] = comp
        steppers["compiled_transient"] = comp_transient
    times = _interleaved(steppers, steps, warmup)
    row: dict[str, Any] = {"n_state": params.n_state, "n_meas": params.n_measurement}
    for name, t in times.items():
        row[f"{name}_us_p50"] = float(np.median(t))
        row[f"{name}_us_p99"] = float(np.percentile(t, 99))
    row["speedup_vs_filterpy"] = row["filterpy_us_p50"] / row["ours_us_p50"]
    row["speedup_vs_dense"] = row["dense_us_p50"] / row["ours_us_p50"]
    row["transient_speedup_vs_filterpy"] = row["filterpy_us_p50"] / row["ours_transient_us_p50"]
    if "compiled" in times:
        row["compiled_speedup_vs_filterpy"] = row["filterpy_us_p50"] / row["compiled_us_p50"]
        row["compiled_transient_speedup_vs_filterpy"] = (
            row["filterpy_us_p50"] / row["compiled_transient_us_p50"]
        )
    row["max_abs_diff"] = worst
    row["M"], row["N"], row["d_f"], row["d_c"] = m, n, d_f, d_c
    return row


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
        ``{"sizes": names, "n": [...], "exponent": {impl: slope}}``: the cost grows like
        ``n ** slope`` over that range. Implementations missing from a row are left out.
    """
    rows = [sizes[name] for name in names if name in sizes]
    log_n = np.log([float(r["n_state"]) for r in rows])
    impls = ("ours", "dense", "filterpy", "compiled")
    exponents: dict[str, float] = {}
    for impl in impls:
        key = f"{impl}_us_p50"
        if len(rows) >= 2 and all(key in r for r in rows):
            slope = np.polyfit(log_n, np.log([float(r[key]) for r in rows]), 1)[0]
            exponents[impl] = float(slope)
    return {
        "sizes": [n for n in names if n in sizes],
        "n": [int(r["n_state"]) for r in rows],
        "exponent": exponents,
    }


def _machine(blas: list[dict[str, Any]]) -> dict[str, Any]:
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


def run_benchmark(*, quick: bool = False, seed: int = 20240521) -> dict[str, Any]:
    """Time one SSHC step of the fast, dense and filterpy implementations at several sizes.

    Parameters
    ----------
    quick : bool
        Few steps (finishes in a few seconds) instead of the full run.
    seed : int
        Seed of the random synergy maps and input streams.

    Returns
    -------
    dict
        JSON-able: ``{"machine": {...}, "config": {...}, "sizes": {name: row}, "growth": {...},
        "batched": {...}, "batched_shared": {...}}``.
        Each row holds ``ours_us_p50``, ``ours_us_p99``, ``dense_us_p50``, ``dense_us_p99``,
        ``filterpy_us_p50``, ``filterpy_us_p99`` (microseconds per step), ``speedup_vs_filterpy``
        and ``speedup_vs_dense`` (ratios of medians), ``ours_transient_us_p50``/``_p99`` and
        ``transient_speedup_vs_filterpy`` (the same step with its factor memo cleared before every
        call: the cost while the covariance still changes), ``n_state``, ``n_meas`` and the largest
        difference seen in the agreement check. ``batched["by_batch"][B]`` holds the batched call
        time, controller-steps per second and the speedup over looping the single fast step. With
        numba, rows also hold ``compiled_us_p50``, ``compiled_us_p99``,
        ``compiled_speedup_vs_filterpy`` and their ``compiled_transient_`` counterparts, and batch
        entries ``compiled_us_per_controller``, ``compiled_controller_steps_per_s`` and
        ``compiled_speedup_vs_loop``. Every column times the function a user calls
        (``fast_sshc_step``, ``sshc_step``, ``compiled_sshc_step``, filterpy's ``predict`` and
        ``update`` with the SSHC's input and output), Python overhead included.
        ``growth`` is :func:`growth_exponents` of the delay sweep. ``batched``
        (:func:`sshc.bench_members.bench_member_batches`) gives every member its own ``Q`` (a
        tuning sweep: one covariance per member); ``batched_shared``
        (:func:`sshc.bench_shared.bench_shared_batches`) times members that share one filter's
        parameters (Monte Carlo trials: one covariance and gain for all).

    Raises
    ------
    RuntimeError
        If the implementations disagree by more than 1e-9 before timing.
    """
    from threadpoolctl import threadpool_info, threadpool_limits  # lazily: benchmark-only dependency

    steps, warmup, reps = (150, 150, 5) if quick else (3000, 200, 40)
    with threadpool_limits(limits=1):
        blas = threadpool_info()
        sizes = {
            name: _bench_size(*shape, steps=steps, warmup=warmup, seed=seed + k)
            for k, (name, shape) in enumerate(SIZES.items())
        }
        from sshc.bench_members import bench_member_batches  # both build on this module's helpers
        from sshc.bench_shared import bench_shared_batches

        batched = bench_member_batches(BATCH_SIZES, reps, seed)
        batched_shared = bench_shared_batches(BATCH_SIZES, reps, seed)
    return {
        "machine": _machine(blas),
        "config": {
            "quick": quick,
            "steps": steps,
            "warmup": warmup,
            "batch_reps": reps,
            "transition": "shift",
        },
        "sizes": sizes,
        "growth": growth_exponents(sizes),
        "batched": batched,
        "batched_shared": batched_shared,
    }


def format_table(result: dict[str, Any]) -> str:
    """A plain-text table of :func:`run_benchmark`'s result."""
    head = (
        f"{'size':<11}{'n':>4}{'m':>4} | {'ours p50':>9}{'p99':>8} | {'dense p50':>9}{'p99':>8} | "
        f"{'filterpy p50':>12}{'p99':>8} | {'vs filterpy':>11}{'vs dense':>9}"
    )
    with_compiled = all("compiled_us_p50" in r for r in result["sizes"].values())
    if with_compiled:
        head += f" | {'compiled p50':>12}{'vs filterpy':>12}"
    lines = ["one SSHC step, microseconds (BLAS 1 thread)", head, "-" * len(head)]
    for name, r in result["sizes"].items():
        cells: tuple[str, ...] = (
            f"{name:<11}{r['n_state']:>4}{r['n_meas']:>4}",
            f"{r['ours_us_p50']:>9.1f}{r['ours_us_p99']:>8.1f}",
            f"{r['dense_us_p50']:>9.1f}{r['dense_us_p99']:>8.1f}",
            f"{r['filterpy_us_p50']:>12.1f}{r['filterpy_us_p99']:>8.1f}",
            f"{r['speedup_vs_filterpy']:>10.2f}x{r['speedup_vs_dense']:>8.2f}x",
        )
        if with_compiled:
            cells += (f"{r['compiled_us_p50']:>12.1f}{r['compiled_speedup_vs_filterpy']:>11.2f}x",)
        lines.append(" | ".join(cells))
    lines += [
        "",
        "the same steps with the factor memo cleared before each (a step whose covariance changed;",
        "above, a step reuses the factor of S once P has reached its fixed point)",
    ]
    thead = f"{'size':<11} | {'ours p50':>9}{'vs filterpy':>12}"
    if with_compiled:
        thead += f" | {'compiled p50':>12}{'vs filterpy':>12}"
    lines += [thead, "-" * len(thead)]
    for name, r in result["sizes"].items():
        line = f"{name:<11} | {r['ours_transient_us_p50']:>9.1f}{r['transient_speedup_vs_filterpy']:>11.2f}x"
        if with_compiled:
            line += (
                f" | {r['compiled_transient_us_p50']:>12.1f}"
                f"{r['compiled_transient_speedup_vs_filterpy']:>11.2f}x"
            )
        lines.append(line)
    growth = result.get("growth")
    if growth and growth["exponent"]:
        fits = ", ".join(f"{impl} {k:.2f}" for impl, k in growth["exponent"].items())
        lines += ["", f"cost ~ n^k over n = {growth['n']} ({', '.join(growth['sizes'])}): {fits}"]
    from sshc.bench_members import format_member_table  # both build on this module's helpers
    from sshc.bench_shared import format_shared_table

    lines += ["", format_member_table(result["batched"])]
    if "batched_shared" in result:
        lines += ["", format_shared_table(result["batched_shared"])]
    m = result["machine"]
    lines += ["", f"{m['processor']}, {m['cpu_count']} CPUs, load {m['load_average']}, numpy {m['numpy']}"]
    return "\n".join(lines)
