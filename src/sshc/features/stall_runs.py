"""A run of stall evidence: the pending samples located together and added to a posterior.

The stall posteriors (:mod:`sshc.features.stall_tracks`) gather one evidence sample per step and
add a run of them at once. This module holds the samples still to be located, locates a run in
one call, and adds it to one coordinate's log-likelihood grid in the order of the samples, so
that the posterior is the same bits as adding the samples one by one. ``K`` samples of ``B``
members, ``M`` control coordinates, ``S`` grid points.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np
from numpy.typing import NDArray

from sshc._validate import BoolArray, FloatArray
from sshc.estimation.plan import FeedbackReduction, FilterPlan
from sshc.features.evidence import FeedbackPositions, evidence_from, reduced_evidence, reduced_positions

__all__ = ["Sample", "Unlocated", "Unreduced", "free_run", "located_run", "run_added"]


class Unlocated(NamedTuple):
    """A feedback sample whose positions are still to be found
    (:func:`~sshc.features.evidence.evidence_from`'s arguments for its B members)."""

    plan: FilterPlan
    p: FloatArray
    params: NDArray[np.intp]
    feedback: FloatArray
    valid: BoolArray | None


class Unreduced(NamedTuple):
    """A feedback sample ``(B, N)`` of an affine map, every row used, whose positions are still to
    be found (:func:`~sshc.features.evidence.reduced_positions` with ``reduction``); its rows as
    lists of Python floats (the same numbers, put in an array for the run in one call)."""

    reduction: FeedbackReduction
    feedback: list[list[float]]


#: A pending sample: its free course ``f_k`` ((B, M), or one member's M floats) and its evidence.
Sample = tuple[Any, FeedbackPositions | Unlocated | Unreduced]


def located_run(pending: tuple[Sample, ...], b: int) -> tuple[FloatArray, FloatArray]:
    """The positions (K, B, M) and the diagonal of their covariances (K or 1, B, M) of the
    pending samples, the :class:`Unlocated` ones located together in one call."""
    evidence = [sample[1] for sample in pending]
    first = evidence[0]
    if isinstance(first, Unreduced):
        red, feedback = first.reduction, []  # (K, B, N) rows
        for e in evidence:
            if not (isinstance(e, Unreduced) and e.reduction is red):
                break
            feedback.append(e.feedback)
        else:  # every row of one reduction at every step: one covariance for the whole run
            return reduced_positions(red, np.array(feedback)), np.diagonal(red.r_y)[None, None, :]
    located: list[FeedbackPositions | None] = []
    later: list[Unlocated] = []
    for e in evidence:
        if isinstance(e, Unlocated):
            later.append(e)
            located.append(None)
        else:
            located.append(
                reduced_evidence(e.reduction, np.array(e.feedback)) if isinstance(e, Unreduced) else e
            )
    if later:
        together = _locate_together(later)
        rows = iter(range(0, len(later) * b, b))
        for k, sample in enumerate(located):
            if sample is None:
                i = next(rows)
                part = slice(i, i + b)
                located[k] = FeedbackPositions(
                    together.positions[part], together.information[part], together.covariance[part]
                )
    done = [sample for sample in located if sample is not None]
    positions = np.stack([sample.positions for sample in done])
    covariance = done[0].covariance
    if all(sample.covariance is covariance for sample in done):
        return positions, np.einsum("bmm->bm", covariance)[None]
    return positions, np.einsum("kbmm->kbm", np.stack([sample.covariance for sample in done]))


def _locate_together(samples: list[Unlocated]) -> FeedbackPositions:
    """:class:`Unlocated` samples of B members each, located in one call (stacked in order)."""
    plan = samples[0].plan
    valid = None
    if any(s.valid is not None for s in samples):
        every = np.ones(samples[0].feedback.shape, dtype=bool)
        valid = np.concatenate([every if s.valid is None else s.valid for s in samples])
    return evidence_from(
        plan,
        np.concatenate([s.p for s in samples]),
        np.concatenate([s.params for s in samples]),
        np.concatenate([s.feedback for s in samples]),
        valid,
    )


def free_run(pending: tuple[Sample, ...], b: int, m: int) -> FloatArray:
    """The pending samples' free courses ``f_k``, (K, B, M)."""
    frees = [sample[0] for sample in pending]
    if all(type(f) is tuple for f in frees):
        return np.array(frees, dtype=np.float64).reshape(len(frees), 1, m)
    return np.stack([np.reshape(np.asarray(f, dtype=np.float64), (b, m)) for f in frees])


def run_added(
    grid: FloatArray,
    log_likelihood: FloatArray,
    direction: FloatArray,
    free: FloatArray,
    positions: FloatArray,
    coefficient: FloatArray,
    active: BoolArray,
) -> FloatArray:
    """One coordinate's log-likelihood ``(B, S)`` with a run of K samples added, one after another.

    Sample k adds ``coefficient_k * (m_k - min(f_k, c))^2`` (``max`` moving down) to each grid
    point c of the members it is ``active`` for, with ``direction`` (B,), ``free`` and
    ``positions`` (K, B), ``coefficient`` (``-0.5 / var_k``) and ``active`` (K or 1, B). Points
    behind a track's start (``-inf``) stay so and are not added to. Ahead of one member's whole
    run (past every ``f_k``) every sample adds the same number to every point, so where the
    log-likelihood is flat there (as free motion leaves it) the sum is formed once.
    """
    b = log_likelihood.shape[0]
    alive = np.flatnonzero(log_likelihood[0] > -np.inf if b == 1 else (log_likelihood > -np.inf).any(axis=0))
    if alive.size == 0:
        return log_likelihood
    lo, hi = int(alive[0]), int(alive[-1]) + 1
    out = log_likelihood.copy()
    if b == 1 and direction[0] != 0.0:
        f = free[:, 0]
        if direction[0] > 0.0:  # ahead: c >= every f_k, where min(f_k, c) = f_k
            flat = (lo + int(np.searchsorted(grid[lo:hi], f.max(), "left")), hi)
        else:  # c <= every f_k
            flat = (lo, lo + int(np.searchsorted(grid[lo:hi], f.min(), "right")))
        a, z = flat
        if z - a > 1 and bool((log_likelihood[0, a:z] == log_likelihood[0, a]).all()):
            terms = coefficient[:, 0] * np.square(positions[:, 0] - f)  # the grid's terms there
            if not active.all():
                terms = np.where(active[:, 0], terms, 0.0)
            value = float(log_likelihood[0, a])
            for term in terms.tolist():
                value = value + term
            out[0, a:z] = value
            lo, hi = (lo, a) if a > lo else (z, hi)
            if lo >= hi:
                return out
    points = grid[lo:hi]
    # The run's rows one after another below the posterior: a sum over the leading axis adds
    # them in order. The terms are formed in place.
    k = free.shape[0]
    rows = np.empty((k + 1, b, hi - lo))
    rows[0] = log_likelihood[:, lo:hi]
    term = rows[1:]
    f = free[:, :, None]
    up = direction > 0.0
    moving = direction != 0.0  # the rows whose values count (the others add 0)
    if up[moving].all():
        np.minimum(f, points, out=term)  # (K, B, S)
    elif not up[moving].any():
        np.maximum(f, points, out=term)
    else:
        term[...] = np.where(up[None, :, None], np.minimum(f, points), np.maximum(f, points))
    np.subtract(positions[:, :, None], term, out=term)
    np.square(term, out=term)
    np.multiply(coefficient[:, :, None], term, out=term)
    if not active.all():
        np.copyto(term, 0.0, where=~active[:, :, None])
    out[:, lo:hi] = np.add.reduce(rows, axis=0)
    return out
