"""The push test's state, in two forms: ``PushTracks`` for B members, ``OneTracks`` for one.

:class:`PushTracks` holds B members' windows as arrays. For a controller of one member,
:class:`OneTracks` holds the same values as tuples of Python floats and its counts as ints, so that
a step shifts a tuple instead of copying arrays. :func:`one_member` and :func:`as_tracks` convert
exactly between the two forms, and :func:`noise_taken_in` takes a feedback reading into the noise
readings with :func:`~sshc.features.push_noise.taken_in`'s numbers. No test is decided here:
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

__all__ = ["OneTracks", "PushTracks", "as_tracks", "noise_taken_in", "one_member", "one_noise_scale"]

IntArray = NDArray[np.int64]
Rows = tuple[tuple[float, ...], ...]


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
    numbers.

    Attributes
    ----------
    rest : int
        Samples since the command was last nonzero.
    reference : ndarray, shape (1, M)
        ``p_ref``.
    positions : tuple of W tuples of M floats
        The last ``W`` positions ``z``, oldest first (the newest ``n_positions`` valid).
    n_positions : int
    feedback : tuple of K + 2 tuples of N floats
        The last ``K + 2`` feedback readings, oldest first (the newest ``seen`` valid; NaN: not used).
    seen : int
    restarts : int
    ordered : list of float, or None
        The usable squared second differences of the full window, sorted (while the test runs;
        never modified once in a state).
    bound : SkipBound or None
        What the last scan lets the next samples skip.
    """

    rest: int
    reference: FloatArray
    positions: Rows
    n_positions: int
    feedback: Rows
    seen: int
    restarts: int
    ordered: list[float] | None = None
    bound: SkipBound | None = None


def one_member(tracks: PushTracks) -> OneTracks:
    """The :class:`OneTracks` of ``tracks`` of one member (the same values)."""
    return OneTracks(
        int(tracks.rest[0]),
        tracks.reference,
        tuple(map(tuple, tracks.positions[0].tolist())),
        int(tracks.n_positions[0]),
        tuple(map(tuple, tracks.feedback[0].tolist())),
        int(tracks.seen[0]),
        int(tracks.restarts[0]),
        tracks.ordered,
        tracks.bound,
    )


def as_tracks(one: OneTracks) -> PushTracks:
    """The :class:`PushTracks` of the one member that ``one`` holds (the same values)."""
    return PushTracks(
        rest=np.array([one.rest], dtype=np.int64),
        reference=one.reference,
        positions=np.array(one.positions, dtype=np.float64)[None],
        n_positions=np.array([one.n_positions], dtype=np.int64),
        feedback=np.array(one.feedback, dtype=np.float64)[None],
        seen=np.array([one.seen], dtype=np.int64),
        restarts=np.array([one.restarts], dtype=np.int64),
        full=one.seen == len(one.feedback),
        ordered=one.ordered,
        bound=one.bound,
    )


def noise_taken_in(
    one: OneTracks, reading: tuple[float, ...], keep_sorted: bool
) -> tuple[Rows, int, list[float] | None]:
    """The readings, count and sorted values after ``reading`` (N,) is taken in, as
    :func:`~sshc.features.push_noise.taken_in` forms them; ``keep_sorted`` False drops the sorted
    values instead of updating them. The squared second differences are
    :func:`~sshc.features.push_noise.squared`'s, written out."""
    old = one.feedback
    readings = (*old[1:], reading)
    ordered = one.ordered
    if ordered is None or not keep_sorted:
        return readings, one.seen + 1 if one.seen < len(old) else one.seen, None
    ordered = ordered.copy()
    for a, b, c in zip(old[0], old[1], old[2]):  # the difference leaving the window
        if c != b and b != a:
            d = c - 2.0 * b + a
            if d * d > 0.0:  # neither NaN nor held
                del ordered[bisect_left(ordered, d * d)]
    for a, b, c in zip(old[-2], old[-1], reading):  # the one entering it
        if c != b and b != a:
            d = c - 2.0 * b + a
            if d * d > 0.0:
                insort(ordered, d * d)
    return readings, one.seen, ordered


def one_noise_scale(one: OneTracks, r_f: FloatArray) -> tuple[list[float] | None, float]:
    """The sorted values of ``one`` (its full window kept sorted from now on) and its measured
    noise scale (:func:`~sshc.features.push_noise.measured_noise_scale`'s number, a Python float)."""
    ordered = one.ordered
    if ordered is None and one.seen == len(one.feedback):
        ordered = sorted_window(as_tracks(one)).ordered
    scale = median_noise_scale(ordered, len(one.feedback) - 2, r_f)
    if scale is None:
        scale = float(measured_noise_scale(as_tracks(one), r_f)[0])
    return ordered, scale
