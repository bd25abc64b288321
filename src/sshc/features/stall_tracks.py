"""The stall posteriors: per control coordinate, where the hand's motion along it stopped.

The state and pure functions behind :mod:`sshc.features.stall` (its docstring gives the model):
the contact grids, the tracks a command begins and moves on, the evidence gathered from the
feedback and added to the posteriors in runs (:mod:`sshc.features.stall_runs`), and the
posterior's quantiles. Batch-first: ``B`` members, ``M`` control coordinates, ``S_i`` grid points
of coordinate ``i``; one member's free course may be kept on Python floats.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np

from sshc._validate import FloatArray
from sshc.features.base import clip, replaced
from sshc.features.evidence import FeedbackPositions
from sshc.features.stall_runs import Sample, Unlocated, Unreduced, free_run, located_run, run_added
from sshc.synergy.base import Box

__all__ = [
    "PENDING",
    "Lanes",
    "StallTracks",
    "Unlocated",
    "Unreduced",
    "advance_tracks",
    "condition_tracks",
    "free_course",
    "gathered",
    "initial_tracks",
    "moved_on_lanes",
    "settled_tracks",
    "stall_grids",
    "stall_quantile",
    "stall_quantiles",
    "with_arrays",
    "with_lanes",
]

#: Evidence samples gathered before they are added to the posteriors in one pass (the sum is
#: formed in the same order, so the posteriors are the same bits as adding them one by one).
PENDING = 32
#: One member's free course on Python floats: D + 1 samples of M coordinates, oldest first.
Lanes = tuple[tuple[float, ...], ...]


class StallTracks(NamedTuple):
    """The stall posteriors of B members.

    Attributes
    ----------
    direction : ndarray, shape (B, M)
        +1 or -1 while the command moves a coordinate up or down, 0 when it has no track.
    start : ndarray, shape (B, M)
        The coordinate where its track began.
    free : ndarray, shape (B, D + 1, M), or Lanes
        The free course of the last ``D + 1`` samples, oldest first: ``free[:, 0]`` is ``f_k``.
        One member's may be kept as :data:`Lanes` instead (the same numbers as Python floats,
        ``free[0]`` is ``f_k``; :func:`free_course` gives the array).
    log_likelihood : tuple of M ndarrays, shape (B, S_i)
        Unnormalised log-posterior of the contact on coordinate i's grid (``-inf`` behind the start),
        without the evidence still ``pending`` (:func:`settled_tracks` adds it).
    pending : tuple of (f_k, evidence)
        Evidence samples gathered since the posteriors were last formed, oldest first: each its
        free course ``f_k`` and the feedback's :class:`FeedbackPositions`, or an
        :class:`Unlocated` or :class:`Unreduced` sample to be located when the posteriors are formed.
    """

    direction: FloatArray
    start: FloatArray
    free: Any
    log_likelihood: tuple[FloatArray, ...]
    pending: tuple[Sample, ...] = ()


def free_course(tracks: StallTracks) -> FloatArray:
    """The free courses as an array (B, D + 1, M), whichever way they are kept."""
    free = tracks.free
    return np.array(free)[None] if type(free) is tuple else free


def with_lanes(tracks: StallTracks) -> StallTracks:
    """One member's tracks with the free course kept as :data:`Lanes`."""
    free = tracks.free
    if type(free) is tuple:
        return tracks
    return tracks._replace(free=tuple(tuple(row) for row in free[0].tolist()))


def with_arrays(tracks: StallTracks) -> StallTracks:
    """The tracks with the free course kept as an array (B, D + 1, M)."""
    return tracks if type(tracks.free) is not tuple else tracks._replace(free=free_course(tracks))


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
    grids: tuple[FloatArray, ...],
    tracks: StallTracks,
    located: FeedbackPositions | Unlocated | Unreduced,
) -> StallTracks:
    """The tracks with one more evidence sample pending (its free course ``f_k`` with it), the
    run added to the posteriors once it holds :data:`PENDING` samples."""
    direction, start, free, log_likelihood, pending = tracks
    sample = (free[0] if type(free) is tuple else free[:, 0], located)
    pending = (*pending, sample)
    tracks = tuple.__new__(StallTracks, (direction, start, free, log_likelihood, pending))
    return settled_tracks(grids, tracks) if len(pending) >= PENDING else tracks


def settled_tracks(grids: tuple[FloatArray, ...], tracks: StallTracks) -> StallTracks:
    """The tracks with their pending evidence added to the posteriors, one sample after another.

    Under the hypothesis "stopped at c" sample k adds ``-(m_k - min(f_k, c))^2 / (2 var_k)``
    (``max`` moving down) to the log-likelihood of c, on the active members of every coordinate
    some joint feels. The directions are those of the whole pending run (they change only after
    the tracks have been settled)."""
    if not tracks.pending:
        return tracks
    b, m = tracks.direction.shape
    pending = tracks.pending
    free = free_run(pending, b, m)  # (K, B, M)
    positions, variance = located_run(pending, b)  # (K, B, M), (K or 1, B, M)
    felt = variance > 0.0  # a coordinate no joint feels gathers nothing
    precision = np.where(felt, 1.0 / np.where(felt, variance, 1.0), 0.0)
    out = list(tracks.log_likelihood)
    for i, grid in enumerate(grids):
        direction = tracks.direction[:, i]
        active = (direction != 0.0)[None, :] & felt[:, :, i]  # (K or 1, B)
        if active.any():
            out[i] = run_added(
                grid, out[i], direction, free[:, :, i], positions[:, :, i], -0.5 * precision[:, :, i], active
            )
    return tracks._replace(log_likelihood=tuple(out), pending=())


def stall_quantile(
    grid: FloatArray, log_likelihood: FloatArray, direction: FloatArray, q: float
) -> FloatArray:
    """The posterior's ``q`` quantile on ``grid`` for each member, (B,), counted from the start of
    the motion (from below when moving up, from above when moving down)."""
    return stall_quantiles(grid, log_likelihood, direction, (q,))[0]


def stall_quantiles(
    grid: FloatArray,
    log_likelihood: FloatArray,
    direction: FloatArray,
    qs: tuple[float, ...],
    no_stall: float = 0.0,
) -> list[FloatArray]:
    """:func:`stall_quantile` of each of ``qs`` from one posterior's distribution function.

    With ``no_stall`` > 0 the prior puts that mass on "nothing stopped the hand before the box's
    edge" and spreads the rest uniformly over the grid ahead of the start. A stop at the edge is
    no stop (the free course is clipped there), so that mass goes to the edge's grid point: its
    weight is multiplied by ``1 + no_stall * A / (1 - no_stall)``, ``A`` the points ahead."""
    w = np.exp(log_likelihood - log_likelihood.max(axis=1, keepdims=True))
    up = direction > 0.0
    if up.shape[0] == 1:  # one member: the same numbers without selecting between both orders
        ordered = w if up[0] else np.ascontiguousarray(w[:, ::-1])
    else:
        ordered = np.where(up[:, None], w, w[:, ::-1])
    if no_stall > 0.0:  # the edge ahead is the last point in this order; w is this call's own
        ahead = np.count_nonzero(np.isfinite(log_likelihood), axis=1)
        ordered[:, -1] *= 1.0 + no_stall * ahead / (1.0 - no_stall)
    cdf = np.cumsum(ordered, axis=1) / ordered.sum(axis=1, keepdims=True)
    out = []
    last = grid.size - 1
    for q in qs:
        if up.shape[0] == 1:  # the same index and grid point without the arrays of one entry
            i = min(int(np.count_nonzero(cdf < q)), last)
            out.append(np.array([grid[i] if up[0] else grid[last - i]]))
            continue
        index = np.minimum((cdf < q).sum(axis=1), last)
        out.append(np.where(up, grid[index], grid[::-1][index]))
    return out


def _moved_on(
    free: FloatArray, direction: list[float], command: list[float], box: Box, dt: float
) -> FloatArray:
    """One member's free courses (1, D + 1, M) one step on, as :func:`moved_on_lanes` moves them."""
    newest = moved_on_lanes(
        (tuple(free[0, -1].tolist()),), direction, command, box.lower.tolist(), box.upper.tolist(), dt
    )[-1]
    out = np.empty_like(free)
    out[:, :-1] = free[:, 1:]
    out[0, -1] = newest
    return out


def moved_on_lanes(
    free: Lanes,
    direction: list[float] | tuple[float, ...],
    command: list[float],
    lower: list[float] | tuple[float, ...],
    upper: list[float] | tuple[float, ...],
    dt: float,
) -> Lanes:
    """One member's free course one step on, on Python floats: :func:`advance_tracks`'s
    ``clip(box, f + v dt)`` where a track runs (``f`` elsewhere), taking the bound where the
    value equals it as :func:`~sshc.features.base.clip` does (the command and the courses are
    finite)."""
    last = free[-1]
    newest = []
    for i in range(len(last)):
        f = last[i]
        if direction[i] != 0.0:
            f = f + command[i] * dt
            bound = lower[i]
            if not f > bound:  # max(lower, f)
                f = bound
            bound = upper[i]
            if not f < bound:  # min(upper, f)
                f = bound
        newest.append(f)
    return (*free[1:], tuple(newest))


def advance_tracks(
    grids: tuple[FloatArray, ...],
    tracks: StallTracks,
    p: FloatArray,
    command: FloatArray,
    box: Box,
    dt: float,
) -> StallTracks:
    """Begin a track for every coordinate the command starts to move (at ``p`` (B, M)), and move
    every free course on by this step's command (clipped to the box). The free course is
    returned kept as it was given (an array, or one member's :data:`Lanes`)."""
    lanes = type(tracks.free) is tuple
    if tracks.direction.shape[0] == 1:  # one member: the same tests on Python floats
        d, c = tracks.direction[0].tolist(), command[0].tolist()
        for di, ci in zip(d, c, strict=True):
            if di == 0.0 and ci != 0.0:
                break
        else:  # nothing starts: the free course moved on as below, on Python floats
            if lanes:
                moved = moved_on_lanes(tracks.free, d, c, box.lower.tolist(), box.upper.tolist(), dt)
                return replaced(tracks, free=moved)
            return replaced(tracks, free=_moved_on(tracks.free, d, c, box, dt))
        any_starting, all_moving = True, False
    else:
        any_starting = bool(np.any((tracks.direction == 0.0) & (command != 0.0)))
        all_moving = bool(np.all(tracks.direction != 0.0))
    if lanes:
        return _begun_lanes(grids, tracks, p, command, box, dt)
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


def _begun_lanes(
    grids: tuple[FloatArray, ...],
    tracks: StallTracks,
    p: FloatArray,
    command: FloatArray,
    box: Box,
    dt: float,
) -> StallTracks:
    """:func:`advance_tracks` of one member whose command starts a track, its free course kept as
    :data:`Lanes`: the batch form's numbers, the copies made on Python floats."""
    tracks = settled_tracks(grids, tracks)
    c, at = command[0].tolist(), p[0].tolist()
    starting = [di == 0.0 and ci != 0.0 for di, ci in zip(tracks.direction[0].tolist(), c, strict=True)]
    signs = [
        (1.0 if ci > 0.0 else -1.0) if s else di  # sign(command) where a track starts
        for s, ci, di in zip(starting, c, tracks.direction[0].tolist(), strict=True)
    ]
    start = [pi if s else si for s, pi, si in zip(starting, at, tracks.start[0].tolist(), strict=True)]
    free = tuple(
        tuple(pi if s else fi for s, pi, fi in zip(starting, at, row, strict=True)) for row in tracks.free
    )
    out = list(tracks.log_likelihood)
    for i, grid in enumerate(grids):
        if starting[i]:
            # Uniform prior over the grid ahead of the start (half a step of slack behind it).
            ahead = signs[i] * (grid - at[i]) >= -0.5 * (grid[1] - grid[0])
            out[i] = np.where(ahead, 0.0, -np.inf)[None]
    direction = np.array([signs])
    last = np.array([free[-1]])
    newest = np.where(direction != 0.0, box.clip(last + command * dt), last)
    return StallTracks(direction, np.array([start]), (*free[1:], tuple(newest[0].tolist())), tuple(out), ())
