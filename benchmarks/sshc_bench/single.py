"""One step of one controller at one size: the default controller, the filter alone, the dense
reference and filterpy, interleaved.

Timed, each as a user calls it:

* ``default_motion``: the project's default controller (``SSHController(params)``: fault
  handling, the stall restart and the rest model) while the user commands a motion;
* ``default_rest``: the same controller at rest, zero command for more than a second before and
  during the timed steps (the rest model holds the estimate and runs its push test only then,
  the stall restart's tracks only in motion);
* ``filter``: the paper's filter alone (``SSHController(params, features=())``), in motion;
* ``filter_transient``: the same with the structured kernel's factor memo emptied before each
  call, the cost of a step whose covariance has not yet settled (above, once the covariance has
  reached its fixed point, a step reuses its factorisation);
* ``dense``: the dense single-filter reference :func:`sshc.estimation.ekf.sshc_step`, in motion;
* ``filterpy``: filterpy's ExtendedKalmanFilter on the identical model (:mod:`sshc_bench.reference`);
* with ``breakdown``, each default feature alone on the filter, in motion and at rest
  (``fault_handling_motion``, ..., ``rest_hold_rest``): what each adds to the filter alone.

Each controller has its own copy of the parameters (so its own plan and memo, as a user's one
controller would). Before timing, the filter alone, the dense reference and filterpy must agree to
:data:`sshc_bench.reference.AGREEMENT_TOL` on the same inputs.
"""

from __future__ import annotations

import copy
from collections.abc import Callable
from typing import Any

import numpy as np

from sshc.controllers.sshc import SSHController
from sshc.estimation.ekf import initial_state, sshc_step
from sshc.estimation.model import SSHCParams
from sshc_bench.models import (
    SIZES,
    Streams,
    make_controller,
    make_params,
    motion_stream,
    rest_lead,
    rest_position,
    rest_stream,
)
from sshc_bench.reference import FilterpyRunner, check_agreement
from sshc_bench.timing import interleaved, percentiles

__all__ = ["AGREEMENT_STEPS", "BREAKDOWN", "IMPLEMENTATIONS", "bench_size", "bench_streams"]

#: The timed implementations, in the order of the table.
IMPLEMENTATIONS: tuple[str, ...] = (
    "default_motion",
    "default_rest",
    "filter",
    "filter_transient",
    "dense",
    "filterpy",
)
#: The default features, each timed alone on the filter with ``breakdown``.
BREAKDOWN: tuple[str, ...] = ("fault_handling", "stall_restart", "rest_hold")
#: Steps of the agreement check before timing.
AGREEMENT_STEPS = 50


def _own(params: SSHCParams) -> SSHCParams:
    """An equal parameter object of its own (its own filter plan and factor memo)."""
    return copy.copy(params)


def bench_streams(params: SSHCParams, total: int, seed: int) -> tuple[Streams, Streams, int]:
    """The motion stream of ``total`` steps, the rest stream (``lead`` untimed steps, then
    ``total``) and ``lead``, drawn from ``seed`` as the timing draws them."""
    rng = np.random.default_rng(seed)
    motion = motion_stream(params, total, rng)
    lead = rest_lead(params)
    return motion, rest_stream(params, lead + total, rng), lead


def _steppers(
    params: SSHCParams, total: int, seed: int, breakdown: bool = False
) -> tuple[dict[str, Callable[[int], object]], dict[str, Any]]:
    """The steppers of every implementation, and the agreement check on the same motion inputs."""
    motion, rest, lead = bench_streams(params, total, seed)
    agreement = check_agreement(params, motion.feedback, motion.command, min(AGREEMENT_STEPS, total))

    # Rows made once, so that no stepper pays for indexing the input arrays in its timing.
    fb, cmd = list(motion.feedback), list(motion.command)
    rest_fb, rest_cmd = list(rest.feedback[lead:]), list(rest.command[lead:])

    moving = make_controller(_own(params), default=True)
    resting = make_controller(_own(params), default=True)
    resting.reset(rest_position(params))
    for k in range(lead):
        resting.step(rest.feedback[k], rest.command[k])
    alone = make_controller(_own(params), default=False)
    transient = make_controller(_own(params), default=False)
    memo = transient.batch.plan.memo
    start = initial_state(params, params.synergy.control_box.clip(np.zeros(params.n_controls)))
    dense_state = {"s": start}
    runner = FilterpyRunner(params, start)

    def dense(i: int) -> None:
        dense_state["s"], _ = sshc_step(params, dense_state["s"], fb[i], cmd[i])

    def filter_transient(i: int) -> None:
        memo.clear()
        transient.step(fb[i], cmd[i])

    steppers: dict[str, Callable[[int], object]] = {
        "default_motion": lambda i: moving.step(fb[i], cmd[i]),
        "default_rest": lambda i: resting.step(rest_fb[i], rest_cmd[i]),
        "filter": lambda i: alone.step(fb[i], cmd[i]),
        "filter_transient": filter_transient,
        "dense": dense,
        "filterpy": lambda i: runner.step(fb[i], cmd[i]),
    }
    if breakdown:
        for name in BREAKDOWN:
            one = make_controller(_own(params), default=True, only=name)
            still = make_controller(_own(params), default=True, only=name)
            still.reset(rest_position(params))
            for k in range(lead):
                still.step(rest.feedback[k], rest.command[k])
            steppers[f"{name}_motion"] = _stepper(one, fb, cmd)
            steppers[f"{name}_rest"] = _stepper(still, rest_fb, rest_cmd)
    return steppers, agreement


def _stepper(ctl: SSHController, fb: list[Any], cmd: list[Any]) -> Callable[[int], object]:
    return lambda i: ctl.step(fb[i], cmd[i])


def bench_size(name: str, steps: int, warmup: int, seed: int, breakdown: bool = False) -> dict[str, Any]:
    """Time one step of every implementation at size ``name`` (a key of :data:`SIZES`).

    Returns
    -------
    dict
        ``{impl}_us_p50`` and ``{impl}_us_p99`` for every name of :data:`IMPLEMENTATIONS`
        (microseconds per call); ratios of medians ``default_motion_over_filter`` and
        ``default_rest_over_filter`` (the cost of the default features), ``speedup_vs_filterpy``
        and ``speedup_vs_dense`` (filterpy or dense over the filter alone),
        ``transient_speedup_vs_filterpy``, ``default_motion_speedup_vs_filterpy`` and
        ``default_rest_speedup_vs_filterpy``; the agreement check's differences (``max_abs_diff``,
        ``filter_vs_dense``, ``filterpy_vs_dense``); ``n_state``, ``n_meas``, ``M``, ``N``,
        ``d_f``, ``d_c`` and ``rest_lead`` (untimed samples at rest before the rest phase's warm-up).
        With ``breakdown`` also ``{feature}_{motion,rest}_us_p50``/``_p99`` and
        ``{feature}_{motion,rest}_over_filter`` for every name of :data:`BREAKDOWN`.
    """
    params = make_params(name, seed)
    total = warmup + steps
    steppers, agreement = _steppers(params, total, seed + 1, breakdown)
    times = interleaved(steppers, steps, warmup)
    m, n, d_f, d_c = SIZES[name]
    row: dict[str, Any] = {"n_state": params.n_state, "n_meas": params.n_measurement}
    for impl in IMPLEMENTATIONS:
        row[f"{impl}_us_p50"], row[f"{impl}_us_p99"] = percentiles(times[impl])
    p50 = {impl: row[f"{impl}_us_p50"] for impl in IMPLEMENTATIONS}
    row["default_motion_over_filter"] = p50["default_motion"] / p50["filter"]
    row["default_rest_over_filter"] = p50["default_rest"] / p50["filter"]
    row["speedup_vs_filterpy"] = p50["filterpy"] / p50["filter"]
    row["speedup_vs_dense"] = p50["dense"] / p50["filter"]
    row["transient_speedup_vs_filterpy"] = p50["filterpy"] / p50["filter_transient"]
    row["default_motion_speedup_vs_filterpy"] = p50["filterpy"] / p50["default_motion"]
    row["default_rest_speedup_vs_filterpy"] = p50["filterpy"] / p50["default_rest"]
    for feature in BREAKDOWN if breakdown else ():
        for phase in ("motion", "rest"):
            key = f"{feature}_{phase}"
            row[f"{key}_us_p50"], row[f"{key}_us_p99"] = percentiles(times[key])
            row[f"{key}_over_filter"] = row[f"{key}_us_p50"] / p50["filter"]
    row |= {key: agreement[key] for key in ("max_abs_diff", "filter_vs_dense", "filterpy_vs_dense")}
    row |= {"M": m, "N": n, "d_f": d_f, "d_c": d_c, "rest_lead": rest_lead(params)}
    return row
