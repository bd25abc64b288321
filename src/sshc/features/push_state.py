"""The push test's state, in two forms: ``PushTracks`` for B members, ``OneTracks`` for one.

:class:`PushTracks` holds B members' windows as arrays. For a controller of one member,
:class:`OneTracks` holds the same values as Python floats, its windows as append-only logs of
tuples and its counts as ints, so that a step appends to a log instead of copying a window; the
newest state updates its sorted noise values in place, and an older one stepped again forms its
own from its window.
:func:`one_member` and :func:`as_tracks` convert exactly between the two forms, and
:func:`noise_taken_in` takes a feedback reading into the noise readings with
:func:`~sshc.features.push_noise.taken_in`'s numbers. No test is decided here:
:mod:`sshc.features.push` decides on either form.
"""

from __future__ import annotations

from bisect import bisect_left, insort
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from sshc._validate import FloatArray
from sshc.features.push_noise import (
    measured_noise_scale,
    median_noise_scale,
    second_differences_of,
    sorted_window,
)
from sshc.features.push_scan import SkipBound

__all__ = [
    "LOG_LIMIT",
    "OneTracks",
    "PushTracks",
    "appended",
    "as_tracks",
    "noise_taken_in",
    "one_member",
    "one_noise_scale",
]

IntArray = NDArray[np.int64]


class PushTracks(NamedTuple):
    """The displacement tests of B members.

    Attributes
    ----------
    rest : ndarray of int, shape (B,)
        Samples since the command was last nonzero.
    reference : ndarray, shape (B, M)
        ``p_ref``; meaningful where ``n_positions`` > 0 or the rest has settled.
    positions : ndarray, shape (B, W, M)
        The last ``W`` positions ``z``, oldest first; the newest ``n_positions`` rows are valid.
    n_positions : ndarray of int, shape (B,)
    feedback : ndarray, shape (B, K + 2, N)
        The last ``K + 2`` feedback vectors, oldest first (the newest ``seen`` valid): the
        readings of the ``K`` second differences the noise is measured over.
    seen : ndarray of int, shape (B,)
    restarts : ndarray of int, shape (B,)
        How many times each member's estimate was restarted.
    second_differences : ndarray, shape (B, K, N)
        (Read-only property.) Squared second differences of the feedback, oldest first
        (``filled`` rows valid).
    filled : ndarray of int, shape (B,)
        (Read-only property.)
    """

    rest: IntArray
    reference: FloatArray
    positions: FloatArray
    n_positions: IntArray
    feedback: FloatArray
    seen: IntArray
    restarts: IntArray
    #: Every member has seen three readings and filled its window of second differences.
    full: bool = False
    #: With one member and a full window: its usable second differences (positive, not NaN),
    #: sorted, so that the median is read off (never modified once in a state; None otherwise).
    ordered: list[float] | None = None
    #: With one member testing: what its last scan lets the next samples skip (None: scan).
    bound: SkipBound | None = None

    #: While members of a batch test: their second differences, kept step by step (None: formed
    #: from ``feedback`` when read).
    differences: FloatArray | None = None

    @property
    def second_differences(self) -> FloatArray:
        """The squared second differences of the feedback ``(B, K, N)``, oldest first."""
        return second_differences_of(self.feedback) if self.differences is None else self.differences

    @property
    def filled(self) -> IntArray:
        """How many of the second differences are valid ``(B,)``."""
        return np.clip(self.seen - 2, 0, self.feedback.shape[1] - 2)


class OneTracks(NamedTuple):
    """The displacement test of one member: the fields of ``PushTracks`` for ``B = 1``, on Python
    numbers, its two windows kept as logs (see :func:`appended`).

    Attributes
    ----------
    rest : int
        Samples since the command was last nonzero.
    reference : ndarray, shape (1, M)
        ``p_ref``.
    positions : list of tuples of M floats
        A log whose ``W`` entries before ``positions_end`` are the last positions ``z``, oldest
        first (the newest ``n_positions`` valid).
    positions_end : int
    n_positions : int
    feedback : list of tuples of N floats
        A log whose ``K + 2`` entries before ``feedback_end`` are the last feedback readings,
        oldest first (the newest ``seen`` valid; NaN: not used).
    feedback_end : int
    seen : int
    restarts : int
    ordered : list of float, or None
        The usable squared second differences of the full window, sorted (while the test runs;
        never modified once in a state).
    bound : SkipBound or None
        What the last scan lets the next samples skip.
    squares : list of tuples of float, or None
        While ``ordered`` is kept: a log beside ``feedback`` (the same length and end), entry ``i``
        the usable squared second differences of the readings ending at ``feedback[i]`` (what
        leaves ``ordered`` when that difference leaves the window; None: formed again).
    """

    rest: int
    reference: FloatArray
    positions: list[tuple[float, ...]]
    positions_end: int
    n_positions: int
    feedback: list[tuple[float, ...]]
    feedback_end: int
    seen: int
    restarts: int
    ordered: list[float] | None = None
    bound: SkipBound | None = None
    squares: list[tuple[float, ...]] | None = None


#: Entries a log holds before it starts again from its window (a copy of the window once per so
#: many samples).
LOG_LIMIT = 4096


def appended(
    log: list[tuple[float, ...]], end: int, length: int, entry: tuple[float, ...]
) -> tuple[list[tuple[float, ...]], int]:
    """The log and end of a window of ``length`` entries before ``end`` with ``entry`` appended.

    A state's window is the ``length`` entries of its log before its ``end``, and no entry before
    an end is ever changed: a log is appended to in place only by the state at its end (the newest),
    so that every older state sharing it keeps its window. Any other state, and a log of
    :data:`LOG_LIMIT` entries, starts a new log from its window.
    """
    if end == len(log) and end < LOG_LIMIT:
        log.append(entry)
        return log, end + 1
    log = log[end - length : end]
    log.append(entry)
    return log, length + 1


def one_member(tracks: PushTracks) -> OneTracks:
    """The :class:`OneTracks` of ``tracks`` of one member (the same values)."""
    positions = list(map(tuple, tracks.positions[0].tolist()))
    feedback = list(map(tuple, tracks.feedback[0].tolist()))
    return OneTracks(
        int(tracks.rest[0]),
        tracks.reference,
        positions,
        len(positions),
        int(tracks.n_positions[0]),
        feedback,
        len(feedback),
        int(tracks.seen[0]),
        int(tracks.restarts[0]),
        tracks.ordered,
        tracks.bound,
        None,
    )


def as_tracks(one: OneTracks, window: int, span: int) -> PushTracks:
    """The :class:`PushTracks` of the one member that ``one`` holds (the same values), of a test
    over ``window`` positions and ``span`` (``K + 2``) readings."""
    positions = one.positions[one.positions_end - window : one.positions_end]
    feedback = one.feedback[one.feedback_end - span : one.feedback_end]
    return PushTracks(
        rest=np.array([one.rest], dtype=np.int64),
        reference=one.reference,
        positions=np.array(positions, dtype=np.float64)[None],
        n_positions=np.array([one.n_positions], dtype=np.int64),
        feedback=np.array(feedback, dtype=np.float64)[None],
        seen=np.array([one.seen], dtype=np.int64),
        restarts=np.array([one.restarts], dtype=np.int64),
        full=one.seen == span,
        ordered=one.ordered if _kept_current(one) else None,  # None: the median from the arrays
        bound=one.bound,
    )


def noise_taken_in(
    one: OneTracks, reading: tuple[float, ...], span: int, keep_sorted: bool
) -> tuple[list[tuple[float, ...]], int, int, list[float] | None, list[tuple[float, ...]] | None]:
    """The readings' log, its end, the count, the sorted values and their squares' log (see
    :class:`OneTracks`) after ``reading`` (N,) is taken into the ``span`` (``K + 2``) readings, as
    :func:`~sshc.features.push_noise.taken_in` forms them; ``keep_sorted`` False drops the sorted
    values instead of updating them. The squared second differences are
    :func:`~sshc.features.push_noise.squared`'s, written out.

    The state at the end of both logs (the newest, see :func:`appended`) updates its sorted values
    in place: every later state appends to the logs, so no other state holds them as its own."""
    log, end = one.feedback, one.feedback_end
    ordered = one.ordered
    if ordered is None or not keep_sorted:
        log, end = appended(log, end, span, reading)
        return log, end, one.seen + 1 if one.seen < span else one.seen, None, None
    first = end - span
    squares = one.squares
    newest = False
    if squares is not None:
        if _kept_current(one):
            newest = end < LOG_LIMIT
        else:  # a later state updated the values in place: formed again from the window
            squares = _squares_log(log, end, span)
            ordered = sorted(v for entry in squares[first + 2 :] for v in entry)
    if not newest:
        ordered = ordered.copy()
    if squares is None:
        for a, b, c in zip(log[first], log[first + 1], log[first + 2], strict=False):  # leaving
            if c != b and b != a:
                d = c - 2.0 * b + a
                if d * d > 0.0:  # neither NaN nor held
                    del ordered[bisect_left(ordered, d * d)]
    else:
        for v in squares[first + 2]:  # leaving: the squares formed when they came in
            del ordered[bisect_left(ordered, v)]
    entering = []
    for a, b, c in zip(log[end - 2], log[end - 1], reading, strict=False):
        if c != b and b != a:
            d = c - 2.0 * b + a
            if d * d > 0.0:
                insort(ordered, d * d)
                entering.append(d * d)
    if squares is not None:
        if newest:
            squares.append(tuple(entering))
        else:
            squares = squares[end - span : end]
            squares.append(tuple(entering))
    log, end = appended(log, end, span, reading)
    return log, end, one.seen, ordered, squares


def _kept_current(one: OneTracks) -> bool:
    """Whether ``one``'s sorted values are its own: no squares' log (never updated in place), or
    the state is at the end of both logs (no later state has updated them)."""
    squares = one.squares
    return squares is None or one.feedback_end == len(one.feedback) == len(squares)


def _squares_log(log: list[tuple[float, ...]], end: int, span: int) -> list[tuple[float, ...]]:
    """The squares' log (see :class:`OneTracks`) of the ``span`` readings before ``end`` of ``log``:
    an entry for every reading of the log up to ``end``, empty before the window's differences."""
    out: list[tuple[float, ...]] = [()] * (end - span + 2)
    for i in range(end - span + 2, end):
        usable = []
        for a, b, c in zip(log[i - 2], log[i - 1], log[i], strict=False):
            if c != b and b != a:
                d = c - 2.0 * b + a
                if d * d > 0.0:
                    usable.append(d * d)
        out.append(tuple(usable))
    return out


def one_noise_scale(
    one: OneTracks, r_f: FloatArray, window: int, span: int
) -> tuple[list[float] | None, list[tuple[float, ...]] | None, float]:
    """The sorted values of ``one`` and their squares' log (its full window kept sorted from now
    on) and its measured noise scale (:func:`~sshc.features.push_noise.measured_noise_scale`'s
    number, a Python float)."""
    ordered, squares = one.ordered, one.squares
    if ordered is None and one.seen == span:
        ordered = sorted_window(as_tracks(one, window, span)).ordered
        squares = _squares_log(one.feedback, one.feedback_end, span)
    scale = median_noise_scale(ordered, span - 2, r_f)
    if scale is None:
        scale = float(measured_noise_scale(as_tracks(one, window, span), r_f)[0])
    return ordered, squares, scale
