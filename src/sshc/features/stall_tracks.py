"""The stall posteriors: per control coordinate, where the hand's motion along it stopped.

The state and pure functions behind :mod:`sshc.features.stall` (its docstring gives the model):
the contact grids, the tracks a command begins and moves on, the evidence gathered from the
feedback and added to the posteriors in runs, and the posterior's quantiles. Batch-first: ``B``
members, ``M`` control coordinates, ``S_i`` grid points of coordinate ``i``.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np
from numpy.typing import NDArray

from sshc._validate import BoolArray, FloatArray
from sshc.estimation.plan import FilterPlan
from sshc.features.base import clip, replaced
from sshc.features.evidence import FeedbackPositions, evidence_from
from sshc.synergy.base import Box

__all__ = [
    "PENDING",
    "StallTracks",
    "Unlocated",
    "advance_tracks",
    "condition_tracks",
    "gathered",
    "initial_tracks",
    "settled_tracks",
    "stall_grids",
    "stall_quantile",
]

#: Evidence samples gathered before they are added to the posteriors in one pass (the sum is
#: formed in the same order, so the posteriors are the same bits as adding them one by one).
PENDING = 32


class Unlocated(NamedTuple):
    """A feedback sample whose positions are still to be found
    (:func:`~sshc.features.evidence.evidence_from`'s arguments for its B members)."""

    plan: FilterPlan
    p: FloatArray
    params: NDArray[np.intp]
    feedback: FloatArray
    valid: BoolArray | None


def _located(pending: tuple[tuple[Any, ...], ...]) -> tuple[tuple[FloatArray, FloatArray, FloatArray], ...]:
    """The pending samples with every :class:`Unlocated` one located, all of them in one call."""
    later = [k for k, sample in enumerate(pending) if isinstance(sample[1], Unlocated)]
    if not later:
        return pending
    samples = [pending[k][1] for k in later]
    b = samples[0].p.shape[0]
    plan = samples[0].plan
    valid = None
    if any(s.valid is not None for s in samples):
        every = np.ones(samples[0].feedback.shape, dtype=bool)
        valid = np.concatenate([every if s.valid is None else s.valid for s in samples])
    located = evidence_from(
        plan,
        np.concatenate([s.p for s in samples]),
        np.concatenate([s.params for s in samples]),
        np.concatenate([s.feedback for s in samples]),
        valid,
    )
    out = list(pending)
    for i, k in enumerate(later):
        rows = slice(i * b, (i + 1) * b)
        out[k] = (pending[k][0], located.positions[rows], located.covariance[rows])
    return tuple(out)


class StallTracks(NamedTuple):
    """The stall posteriors of B members.

    Attributes
    ----------
    direction : ndarray, shape (B, M)
        +1 or -1 while the command moves a coordinate up or down, 0 when it has no track.
    start : ndarray, shape (B, M)
        The coordinate where its track began.
    free : ndarray, shape (B, D + 1, M)
        The free course of the last ``D + 1`` samples, oldest first: ``free[:, 0]`` is ``f_k``.
    log_likelihood : tuple of M ndarrays, shape (B, S_i)
        Unnormalised log-posterior of the contact on coordinate i's grid (``-inf`` behind the start),
        without the evidence still ``pending`` (:func:`settled_tracks` adds it).
    pending : tuple of (free (B, M), positions (B, M), covariance (B, M, M))
        Evidence samples gathered since the posteriors were last formed, oldest first: each its
        free course ``f_k`` and the feedback's positions and covariance, or ``(f_k, Unlocated)``
        for a sample to be located when the posteriors are formed.
    """

    direction: FloatArray
    start: FloatArray
    free: FloatArray
    log_likelihood: tuple[FloatArray, ...]
    pending: tuple[tuple[Any, ...], ...] = ()


def stall_grids(box: Box, step: float) -> tuple[FloatArray, ...]:
    """One grid per coordinate over the control box, spacing ``step``, both edges included."""
    if not (np.all(np.isfinite(box.lower)) and np.all(np.isfinite(box.upper))):
        raise ValueError("stall restart: needs a finite control box (the contact grid spans it)")
    grids = []
    for lo, hi in zip(box.lower, box.upper, strict=True):
        n = max(int(np.ceil((hi - lo) / step)), 1) + 1
        grids.append(np.linspace(lo, hi, n))
    return tuple(grids)


def initial_tracks(grids: tuple[FloatArray, ...], size: int, delay: int) -> StallTracks:
    """B members with no track, free courses of ``delay + 1`` samples."""
    m = len(grids)
    return StallTracks(
        direction=np.zeros((size, m)),
        start=np.zeros((size, m)),
        free=np.zeros((size, delay + 1, m)),
        log_likelihood=tuple(np.zeros((size, g.size)) for g in grids),
    )


def condition_tracks(
    grids: tuple[FloatArray, ...], tracks: StallTracks, located: FeedbackPositions
) -> StallTracks:
    """Add one feedback sample's evidence (:func:`~sshc.features.evidence.feedback_evidence`)
    to every active track: gathered in ``pending``, added to the posteriors every
    :data:`PENDING` samples or when :func:`settled_tracks` asks."""
    if not tracks.direction.any():
        return tracks
    return gathered(grids, tracks, located)


def gathered(
    grids: tuple[FloatArray, ...], tracks: StallTracks, located: FeedbackPositions | Unlocated
) -> StallTracks:
    sample: tuple[Any, ...]
    if isinstance(located, Unlocated):
        sample = (tracks.free[:, 0], located)
    else:
        sample = (tracks.free[:, 0], located.positions, located.covariance)
    tracks = replaced(tracks, pending=(*tracks.pending, sample))
    return settled_tracks(grids, tracks) if len(tracks.pending) >= PENDING else tracks


def settled_tracks(grids: tuple[FloatArray, ...], tracks: StallTracks) -> StallTracks:
    """The tracks with their pending evidence added to the posteriors, one sample after another.

    Under the hypothesis "stopped at c" sample k adds ``-(m_k - min(f_k, c))^2 / (2 var_k)``
    (``max`` moving down) to the log-likelihood of c, on the active members of every coordinate
    some joint feels. The directions are those of the whole pending run (they change only after
    the tracks have been settled)."""
    if not tracks.pending:
        return tracks
    pending = _located(tracks.pending)
    free = np.stack([sample[0] for sample in pending])  # (K, B, M)
    positions = np.stack([sample[1] for sample in pending])
    variance = np.einsum("kbmm->kbm", np.stack([sample[2] for sample in pending]))
    felt = variance > 0.0  # a coordinate no joint feels gathers nothing
    precision = np.where(felt, 1.0 / np.where(felt, variance, 1.0), 0.0)
    out = list(tracks.log_likelihood)
    for i, grid in enumerate(grids):
        direction = tracks.direction[:, i]
        active = (direction != 0.0)[None, :] & felt[:, :, i]  # (K, B)
        if not active.any():
            continue
        # Contacts behind a track's start have log-likelihood -inf, and stay so: only the grid
        # points some member still holds possible are added to.
        alive = np.flatnonzero((out[i] > -np.inf).any(axis=0))
        if alive.size == 0:
            continue
        lo, hi = int(alive[0]), int(alive[-1]) + 1
        points = grid[lo:hi]
        up = direction > 0.0
        f = free[:, :, i, None]
        moving = direction != 0.0  # the rows whose values count (the others add 0)
        if up[moving].all():
            predicted = np.minimum(f, points)  # (K, B, S)
        elif not up[moving].any():
            predicted = np.maximum(f, points)
        else:
            predicted = np.where(up[None, :, None], np.minimum(f, points), np.maximum(f, points))
        term = -0.5 * precision[:, :, i, None] * (positions[:, :, i, None] - predicted) ** 2
        if not active.all():
            term = np.where(active[:, :, None], term, 0.0)
        # One sample after another: a sum over the leading axis adds its rows in order.
        summed = np.add.reduce(np.concatenate([out[i][None, :, lo:hi], term]), axis=0)
        if lo == 0 and hi == grid.size:
            out[i] = summed
        else:
            out[i] = out[i].copy()
            out[i][:, lo:hi] = summed
    return tracks._replace(log_likelihood=tuple(out), pending=())


def stall_quantile(
    grid: FloatArray, log_likelihood: FloatArray, direction: FloatArray, q: float
) -> FloatArray:
    """The posterior's ``q`` quantile on ``grid`` for each member, (B,), counted from the start of
    the motion (from below when moving up, from above when moving down)."""
    w = np.exp(log_likelihood - log_likelihood.max(axis=1, keepdims=True))
    up = direction > 0.0
    ordered = np.where(up[:, None], w, w[:, ::-1])
    cdf = np.cumsum(ordered, axis=1) / ordered.sum(axis=1, keepdims=True)
    index = np.minimum((cdf < q).sum(axis=1), grid.size - 1)
    return np.where(up, grid[index], grid[::-1][index])


def _moved_on(
    free: FloatArray, direction: list[float], command: list[float], box: Box, dt: float
) -> FloatArray:
    """One member's free courses (1, D + 1, M) one step on: :func:`advance_tracks`'s
    ``clip(box, f + v dt)`` where a track runs (``f`` elsewhere) on Python floats, ``min`` and
    ``max`` taking the bound where the value equals it as :func:`~sshc.features.base.clip` does
    (the command and the courses are finite)."""
    newest = [
        f if di == 0.0 else min(hi, max(lo, f + ci * dt))
        for f, di, ci, lo, hi in zip(
            free[0, -1].tolist(), direction, command, box.lower.tolist(), box.upper.tolist(), strict=True
        )
    ]
    out = np.empty_like(free)
    out[:, :-1] = free[:, 1:]
    out[0, -1] = newest
    return out


def advance_tracks(
    grids: tuple[FloatArray, ...],
    tracks: StallTracks,
    p: FloatArray,
    command: FloatArray,
    box: Box,
    dt: float,
) -> StallTracks:
    """Begin a track for every coordinate the command starts to move (at ``p`` (B, M)), and move
    every free course on by this step's command (clipped to the box)."""
    if tracks.direction.shape[0] == 1:  # one member: the same tests on Python floats
        d, c = tracks.direction[0].tolist(), command[0].tolist()
        for di, ci in zip(d, c, strict=True):
            if di == 0.0 and ci != 0.0:
                break
        else:  # nothing starts: the free course moved on as below, on Python floats
            return replaced(tracks, free=_moved_on(tracks.free, d, c, box, dt))
        any_starting, all_moving = True, False
    else:
        any_starting = bool(np.any((tracks.direction == 0.0) & (command != 0.0)))
        all_moving = bool(np.all(tracks.direction != 0.0))
    if not any_starting:  # the same as below with nothing starting
        newest = clip(box, tracks.free[:, -1] + command * dt)
        if not all_moving:
            newest = np.where(tracks.direction != 0.0, newest, tracks.free[:, -1])
        free = np.concatenate([tracks.free[:, 1:], newest[:, None, :]], axis=1)
        return tracks._replace(free=free)
    starting = (tracks.direction == 0.0) & (command != 0.0)
    tracks = settled_tracks(grids, tracks)
    direction = np.where(starting, np.sign(command), tracks.direction)
    start = np.where(starting, p, tracks.start)
    free = np.where(starting[:, None, :], p[:, None, :], tracks.free)
    out = list(tracks.log_likelihood)
    for i, grid in enumerate(grids):
        rows = starting[:, i]
        if rows.any():
            # Uniform prior over the grid ahead of the start (half a step of slack behind it).
            ahead = direction[rows, i, None] * (grid - p[rows, i, None]) >= -0.5 * (grid[1] - grid[0])
            out[i] = out[i].copy()
            out[i][rows] = np.where(ahead, 0.0, -np.inf)
    moving = direction != 0.0
    newest = box.clip(free[:, -1] + command * dt)
    newest = np.where(moving, newest, free[:, -1])
    free = np.concatenate([free[:, 1:], newest[:, None, :]], axis=1)
    return StallTracks(direction, start, free, tuple(out), ())
