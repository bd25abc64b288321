"""The rest model's step for one member, on Python numbers.

:func:`one_restart` and :func:`one_after` are :class:`~sshc.features.rest.RestHold`'s hooks for
a controller of one member, on its :class:`~sshc.features.rest_state.OneRest`, with the numbers of
the batch form (:mod:`sshc.features.rest`): the products of the push test (the innovation's gain
and the directions) are the same numpy calls on the same arrays, and what follows them (Page's
recursion, the threshold, the running mean) is elementwise arithmetic, which Python's floats do
with the same IEEE operations, in the same order. A held step that moved nothing keeps the means'
array it was given instead of writing a copy.
"""

from __future__ import annotations

import math
from itertools import repeat
from operator import add, neg, truediv
from typing import TYPE_CHECKING

import numpy as np

from sshc._validate import FloatArray
from sshc.estimation.layout import FilterState
from sshc.features.base import Step, clip, constant_mask, replaced
from sshc.features.rest_cusum import push_geometry
from sshc.features.rest_noise import as_one_noise, noise_start, one_noise_scale, one_noise_step, rescaled
from sshc.features.rest_state import Bounds, OneRest, logged, onset_sum

if TYPE_CHECKING:
    from sshc.estimation.plan import FilterPlan
    from sshc.features.rest import RestHold

__all__ = ["one_after", "one_restart"]

_NEW = tuple.__new__
assert FilterState._fields[0] == "x"  # what _with_means replaces
#: The diagnostics' flag of one member (read-only).
_ONE = constant_mask((1,), True)


def _with_means(state: FilterState, x: FloatArray) -> FilterState:
    """``state`` with the means ``x`` (``replaced(state, x=x)``'s state, in fewer calls)."""
    return _NEW(FilterState, (x, *state[1:]))


def _moving(command: list[float], finite: bool) -> bool:
    """Whether a command row is nonzero (a non-finite entry counts as zero, as the batch form)."""
    for v in command:  # noqa: SIM110 (a loop costs less than a generator here)
        if v != 0.0 and (finite or math.isfinite(v)):
            return True
    return False


def _started(settings: RestHold, one: OneRest, step: Step) -> OneRest:
    """The rest begins: the reference is the estimate the hold keeps, the CUSUMs start at 0
    (the batch form's geometry, on a batch of one)."""
    plan, m = step.plan, step.plan.n_controls
    p = step.state.x[:, :m]
    jac = np.asarray(plan.synergy.jacobian_batch(p[[0]]), dtype=np.float64)
    params = step.state.group_param[step.state.group]
    r_f = plan.r_f[np.zeros(1, dtype=np.int64) if plan.size == 1 else params[[0]]]
    rows, gain, length = push_geometry(jac, r_f)
    sizes = one.sizes
    if settings.per_direction:
        sizes = np.minimum(float(settings.push_size) * length, float(settings.size))
    count, zeros = 2 * rows.shape[1], [0.0] * m
    return one._replace(
        reference=p.copy(),
        directions=np.array(rows, dtype=np.float64, order="C"),
        gain=np.array(gain, dtype=np.float64, order="C"),
        sizes=np.array(sizes, dtype=np.float64, order="C"),
        value=[0.0] * count,
        onset=[0] * count,
        base=[zeros] * count,
        base_count=[0.0] * count,
        log=[],
        log_end=0,
        mean_sum=zeros,
        mean_count=0.0,
        noise=as_one_noise(noise_start(1, plan.n_joints, r_f)),
        tuned=None,
        posture=None,
    )


def one_restart(settings: RestHold, one: OneRest, step: Step) -> OneRest:
    """:meth:`RestHold.restart` for one member: count the rest; test a held member's feedback and
    restart its estimate where the hand was moved."""
    x = step.state.x
    clean = x if x is one.held_x else None
    rest = 0 if _moving(step.command[0].tolist(), step.command_finite) else one.rest + 1
    settle = settings.settle_for(step.plan)
    if not settings.push_test or rest <= settle:
        return replaced(one, rest=rest, held_x=clean)
    if rest == settle + 1:
        one = _started(settings, one, step)
    if not (step.feedback_finite and step.feedback_valid is None) and not step.usable_feedback().all():
        return replaced(one, rest=rest, held_x=clean)  # a reading missing or rejected: it waits
    plan, bounds = step.plan, one.bounds or _bounds(step.plan)
    z = step.evidence_row()[0]  # where the feedback puts the hand, as Python floats
    posture = one.posture
    if posture is None:
        posture = _posture(plan, one.reference, bounds)
    innovation = np.einsum("bmn,bn->bm", one.gain, step.feedback - posture)
    cached = tuned = one.tuned or _tuned(settings, one)  # the state keeps the sizes R_f gives
    noise = one.noise
    if math.isfinite(settings.noise_ratio):
        if noise.differences < settings.noise_window:
            noise = one_noise_step(noise, step.feedback[0].tolist())
        scale, used = one_noise_scale(noise, settings.noise_ratio, settings.noise_samples)
        if used:  # the batch form's numbers: the same numpy calls on a batch of one
            size = one.sizes if settings.per_direction else float(settings.size)
            k, cap = one.directions.shape[1], float(settings.size)
            innovation, sized = rescaled(innovation, size, np.array([scale]), _ONE, k, cap)
            scaled = 2 * sized[0].tolist()
            tuned = (scaled, [0.5 * s * s for s in scaled])
    t = np.einsum("bkm,bm->bk", one.directions, innovation)[0].tolist()
    log, end, onset = logged(one, z)
    values, onset, base, base_count = _advanced(one, t, tuned, onset, end)
    mean_sum, mean_count = one.mean_sum, one.mean_count
    absorbing = mean_count > 0.0
    if absorbing:
        mean_sum = list(map(add, mean_sum, z))
        mean_count = mean_count + 1.0
    top = max(values)
    fired = top > settings.threshold and all(v == v for v in values)  # numpy's max: NaN wins
    if fired:
        which = values.index(top)  # argmax: the first largest
        mean_sum = onset_sum(base[which], log, onset[which], end)
        mean_count = base_count[which] + float(end - onset[which])
        count, zeros = len(values), [0.0] * len(z)
        values, onset, base, base_count = [0.0] * count, [end] * count, [zeros] * count, [0.0] * count
    reference, restarts = one.reference, one.restarts
    if absorbing or fired:
        divisor = mean_count if mean_count > 1.0 else 1.0
        moved = list(map(truediv, mean_sum, repeat(divisor, len(mean_sum))))
        reference, x = _moved(plan, bounds, x, clean is not None, moved)
        step.state = _with_means(step.state, x)
        posture = None
        clean = x if clean is not None else None
    if fired:
        step.diagnostics["push_restarts"] = _ONE
        restarts += 1
    fields = (rest, one.held, restarts, reference, one.directions, one.gain, one.sizes, values, onset)
    rest_of = (base, base_count, log, end, mean_sum, mean_count, noise, cached, bounds, posture, clean)
    return _NEW(OneRest, fields + rest_of)


def _bounds(plan: FilterPlan) -> Bounds:
    """The control box and the joint limits as Python floats (:class:`OneRest`'s ``bounds``)."""
    box, limits = plan.control_box, plan.synergy.joint_limits
    return (box.lower.tolist(), box.upper.tolist(), limits.lower.tolist(), limits.upper.tolist())


def _within(lower: list[float], values: list[float], upper: list[float]) -> bool:
    """Whether every value is strictly inside its bounds (where a clip keeps it as it is)."""
    for lo, v, hi in zip(lower, values, upper, strict=True):  # noqa: SIM110 (likewise)
        if not lo < v < hi:
            return False
    return True


def _posture(plan: FilterPlan, reference: FloatArray, bounds: Bounds) -> FloatArray:
    """``clip(G(reference))`` to the joint limits (1, N), as the batch form forms it; strictly
    inside them, without the clip's calls."""
    value = np.array(plan.synergy.evaluate_batch(reference), dtype=np.float64)
    if _within(bounds[2], value[0].tolist(), bounds[3]):
        return value
    return clip(plan.synergy.joint_limits, value)


def _advanced(
    one: OneRest, t: list[float], tuned: tuple[list[float], list[float]], onset: list[int], end: int
) -> tuple[list[float], list[int], list[list[float]], list[float]]:
    """Page's recursion of every CUSUM on one sample (``t`` its statistics, already in the log
    that ends at ``end``; ``tuned`` each CUSUM's size and half its square; ``onset`` the CUSUMs'
    onsets in that log): the values, onsets, bases and base counts of
    :func:`~sshc.features.rest_cusum.cusum_step` before the threshold (a CUSUM at zero starts
    again after this sample)."""
    stats = t + list(map(neg, t))
    sizes, halves = tuned
    values: list[float] = []
    onsets: list[int] = []
    base: list[list[float]] = []
    counts: list[float] = []
    zeros = [0.0] * len(one.mean_sum)
    quiet = False
    items = zip(one.value, stats, sizes, halves, onset, one.base, one.base_count, strict=True)
    for old, stat, size, half, j, sums, count in items:  # loops: cheaper than comprehensions
        v = old + (stat * size - half)
        if v <= 0.0:
            quiet = True
            values.append(0.0)
            onsets.append(end)
            base.append(zeros)
            counts.append(0.0)
        else:
            values.append(v)
            onsets.append(j)
            base.append(sums)
            counts.append(count)
    if not quiet:  # every CUSUM goes on: the lists are as they were
        return values, onset, one.base, one.base_count
    return values, onsets, base, counts


def _tuned(settings: RestHold, one: OneRest) -> tuple[list[float], list[float]]:
    """Each CUSUM's size (its direction's, or the settings' single size) and half its square, in
    the order of the batch form's ``0.5 * size * size``."""
    k = one.directions.shape[1]
    sizes = 2 * one.sizes[0].tolist() if settings.per_direction else [float(settings.size)] * (2 * k)
    return sizes, [0.5 * s * s for s in sizes]


def _moved(
    plan: FilterPlan, bounds: Bounds, x: FloatArray, clean: bool, p: list[float]
) -> tuple[FloatArray, FloatArray]:
    """The reference (1, M) at ``p`` (M floats) clipped into the control box as
    :func:`~sshc.features.base.clip` does, and the means ``x`` (1, n) with their position there;
    strictly inside the box, without the clip's calls, and from ``clean`` means (velocity slots
    zero) in one call."""
    inside = _within(bounds[0], p, bounds[1])
    m = len(p)
    if inside and clean:
        x = np.array([p + [0.0] * (x.shape[1] - m)], dtype=np.float64)
        return x[:, :m], x
    reference: FloatArray = np.array([p], dtype=np.float64)
    if not inside:
        reference = clip(plan.control_box, reference)
    x = x.copy()
    x[:, :m] = reference
    return reference, x


def one_after(settings: RestHold, one: OneRest, step: Step) -> OneRest:
    """:meth:`RestHold.after` for one member: a held member's estimate back where the step began
    (its position there, its velocity slots zero)."""
    if one.rest <= settings.settle_for(step.plan):
        return one
    start = step.start_positions
    assert start is not None
    clean = one.held_x
    if start.base is clean and clean is not None:  # already the held means: keep the array
        x = clean
    else:
        x = step.state.x.copy()
        x[:, : start.shape[1]] = start
        x[:, start.shape[1] :] = 0.0
    step.state = _with_means(step.state, x)
    step.diagnostics["rest_hold"] = _ONE
    return _NEW(OneRest, (one.rest, one.held + 1, *one[2:-1], x))  # held and held_x replaced
