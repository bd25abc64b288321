"""The feedback noise the push test measures: squared second differences and their median.

The noise variance is the median of the squared second differences of the joint feedback over
``noise_window`` samples, divided by ``6 * 0.4549`` (a white-noise sample's second difference has
variance ``6 sigma^2``; 0.4549 is the median of chi-square with one degree of freedom). NaN
(missing) differences and those across a reading equal bit for bit to the one before (a held or
stuck value) are left out. One member keeps its usable values sorted while its test runs, so that
the median is read off (:mod:`sshc.features.push_state`). Used by :mod:`sshc.features.push` on the
fields of its ``PushTracks``.
"""

from __future__ import annotations

import math
from typing import Any, TypeVar

import numpy as np

from sshc._validate import BoolArray, FloatArray
from sshc.features.base import replaced

__all__ = [
    "CHI2_1_MEDIAN",
    "measured_noise_scale",
    "median_noise_scale",
    "pushed_in",
    "second_differences_of",
    "sorted_noise_scale",
    "sorted_window",
    "squared",
    "taken_in",
]

#: Median of the chi-square distribution with one degree of freedom.
CHI2_1_MEDIAN = 0.45493642311957283

Tracks = TypeVar("Tracks", bound=Any)


def pushed_in(buffer: FloatArray, value: FloatArray, rows: BoolArray) -> FloatArray:
    """``buffer`` (B, L, ...) with ``value`` (B, ...) appended as its newest row where ``rows``."""
    shifted = np.concatenate([buffer[:, 1:], value[:, None]], axis=1)
    if rows.all():
        return shifted
    return np.where(rows.reshape((-1,) + (1,) * (buffer.ndim - 1)), shifted, buffer)


def second_differences_of(readings: FloatArray) -> FloatArray:
    """The squared second differences ``(B, K, N)`` of the readings ``(B, K + 2, N)`` (oldest
    first); NaN across a reading equal bit for bit to the one before it."""
    newest, middle, oldest = readings[:, 2:], readings[:, 1:-1], readings[:, :-2]
    d2 = (newest - 2.0 * middle + oldest) ** 2
    fresh = (newest != middle) & (middle != oldest)
    return np.where(fresh, d2, np.nan)


def squared(a: float, b: float, c: float) -> float:
    """:func:`second_differences_of` of one joint's readings ``a, b, c`` on Python floats (the square
    as a product: the same rounding)."""
    return (c - 2.0 * b + a) * (c - 2.0 * b + a) if c != b and b != a else math.nan


def taken_in(tracks: Tracks, feedback: FloatArray) -> Tracks:
    """``tracks`` (a ``PushTracks``) with the feedback ``(B, N)`` taken into the readings the noise
    is measured from. The second differences are formed only when they are read (one member's
    sorted values are kept by :func:`sshc.features.push_state.noise_taken_in`)."""
    readings = np.concatenate([tracks.feedback[:, 1:], feedback[:, None]], axis=1)
    kept = tracks.differences
    if kept is not None:  # kept while members test: the newest difference appended
        kept = np.concatenate([kept[:, 1:], second_differences_of(readings[:, -3:])], axis=1)
    if tracks.full:  # every member has its window of readings full
        return replaced(tracks, feedback=readings, differences=kept)
    seen = np.minimum(tracks.seen + 1, readings.shape[1])
    full = bool(np.all(seen == readings.shape[1]))
    return tracks._replace(feedback=readings, seen=seen, full=full, differences=kept)


def kept_differences(tracks: Tracks, keep: bool) -> Tracks:
    """``tracks`` with its second differences kept from now on (``keep``: :func:`taken_in` appends
    each new one instead of their being formed from the readings at every read) or no longer."""
    if keep == (tracks.differences is not None):
        return tracks
    return tracks._replace(differences=second_differences_of(tracks.feedback) if keep else None)


def sorted_window(tracks: Tracks) -> Tracks:
    """``tracks`` of one member with its full window's usable values kept sorted from now on
    (:func:`taken_in` then keeps them so, and the median is read off); unchanged otherwise."""
    if tracks.ordered is not None or not tracks.full or tracks.filled.shape[0] != 1:
        return tracks
    return tracks._replace(
        ordered=sorted(v for v in tracks.second_differences[0].ravel().tolist() if v > 0.0)
    )


def _median(values: FloatArray) -> FloatArray:
    """The median of each row of ``values`` (B, K), as :func:`numpy.median` computes it."""
    k = values.shape[1]
    h = k // 2
    if k % 2:
        return np.partition(values, h, axis=1)[:, h]
    part = np.partition(values, (h - 1, h), axis=1)
    return (part[:, h - 1] + part[:, h]) / 2.0


_ASSUMED: dict[int, tuple[FloatArray, tuple[FloatArray, float]]] = {}


def _assumed_variance(r_f: FloatArray) -> tuple[FloatArray, float]:
    """``R_f``'s mean variance per member, (B,), and the first as a Python float (remembered for
    the plan's read-only arrays)."""
    entry = _ASSUMED.get(id(r_f))
    if entry is not None and entry[0] is r_f:
        return entry[1]
    assumed = np.einsum("bnn->b", r_f) / r_f.shape[1]
    out = (assumed, float(assumed[0]))
    if not r_f.flags.writeable:
        if len(_ASSUMED) > 64:
            _ASSUMED.clear()
        _ASSUMED[id(r_f)] = (r_f, out)
    return out


def sorted_noise_scale(tracks: Any, r_f: FloatArray, minimum_samples: int = 20) -> float | None:
    """:func:`measured_noise_scale` of one member whose window is kept sorted
    (:func:`sorted_window`), as a Python float; None for any other tracks."""
    return median_noise_scale(tracks.ordered, tracks.feedback.shape[1] - 2, r_f, minimum_samples)


def median_noise_scale(
    ordered: list[float] | None, k: int, r_f: FloatArray, minimum_samples: int = 20
) -> float | None:
    """:func:`sorted_noise_scale` from the sorted values ``ordered`` of a window of ``k`` second
    differences (None where they are not kept or ``k`` < ``minimum_samples``)."""
    if ordered is None or k < minimum_samples:
        return None
    n = len(ordered)
    h = n // 2
    middle = 0.0 if n == 0 else ordered[h] if n % 2 else (ordered[h - 1] + ordered[h]) / 2.0
    return max(middle / (6.0 * CHI2_1_MEDIAN) / _assumed_variance(r_f)[1], 1e-6)


def measured_noise_scale(tracks: Any, r_f: FloatArray, minimum_samples: int = 20) -> FloatArray:
    """The measured feedback noise variance over ``R_f``'s mean variance, (B,): 1 until
    ``minimum_samples`` second differences are in, then the median estimate (at least 1e-6).

    ``r_f`` is ``(B, N, N)``, or ``(1, N, N)`` for one shared by every member. NaN (missing) and
    exactly zero (held or stuck readings) second differences are left out; a member with none
    left (a noise-free plant at rest) gets the floor."""
    one = sorted_noise_scale(tracks, r_f, minimum_samples)
    if one is not None:
        return np.array([one])
    assumed = _assumed_variance(r_f)[0]
    size = tracks.seen.shape[0]
    k = tracks.feedback.shape[1] - 2
    window = tracks.second_differences
    if tracks.full and k >= minimum_samples:  # every member's window full: one slice, no copy
        values = window.reshape(size, -1)
        usable = values > 0.0  # False for NaN too
        if usable.all():
            median = _median(values)
        else:
            median = np.array(
                [np.median(v[u]) if u.any() else 0.0 for v, u in zip(values, usable, strict=True)]
            )
        return np.maximum(median / (6.0 * CHI2_1_MEDIAN) / assumed, 1e-6)
    median = np.ones(size)
    # Members that have seen as many samples share one slice (in batched trials, all of them).
    counts = tracks.filled
    first = int(counts[0])
    groups = [first] if (counts == first).all() else np.unique(counts)
    for filled in groups:
        if filled == 0:
            continue
        rows = counts == filled
        values = window[rows, k - int(filled) :].reshape(int(rows.sum()), -1)
        usable = values > 0.0  # False for NaN too
        if usable.all():
            median[rows] = _median(values)
            continue
        # Only the members with a left-out difference need a median of their own length.
        whole = usable.all(axis=1)
        out = np.empty(values.shape[0])
        if whole.any():
            out[whole] = _median(values[whole])
        out[~whole] = [
            np.median(v[u]) if u.any() else 0.0 for v, u in zip(values[~whole], usable[~whole], strict=True)
        ]
        median[rows] = out
    measured = median / (6.0 * CHI2_1_MEDIAN)
    scale = np.maximum(measured / assumed, 1e-6)
    return np.where(counts >= minimum_samples, scale, 1.0)
