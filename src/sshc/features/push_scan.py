"""The push test's scan over the window, and a bound that tells when one member may skip it.

The scan (:func:`scan`) computes, for the last ``j = 1..W`` positions ``z`` of each member,
``llr_j = j/2 (zbar_j - p_ref)^T I (zbar_j - p_ref) / s`` with ``I = J^T R_f^-1 J`` and ``s`` the
measured noise scale (:mod:`sshc.features.push`). Written as ``D_j = sum of the newest j (z - p_ref)``
it is ``|D_j|_I^2 / (2 j s)``, and a sample later ``D_j = D'_{j-1} + e`` (``e`` the newest offset),
so ``k`` samples after a scan, by the triangle inequality in the ``I`` norm,

    |D_j| <= |D'_{j-k}| + |S_k|,       S_k = the sum of the k newest offsets,

where ``D'`` is the scan's. For ``j >= min_samples`` and ``k < min_samples`` every ``j - k >= 1`` is a
length the scan saw, so ``max_j llr_j <= (a_k + |S_k| / sqrt(min_samples))^2 / (2 s)`` with
``a_k = max_i |D'_i| / sqrt(i + k)`` over the lengths ``i`` with ``i + k >= min_samples``. While that
is below the threshold no length can pass it, and the test decides "not moved" without the scan:
the decisions, and so every output, are the scan's (tested). The bound holds only while ``I`` and
``p_ref`` stay those of the scan (no restart; ``I`` the same bits), which :class:`SkipBound` records.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from sshc._validate import FloatArray

__all__ = ["SCAN_SLACK", "SkipBound", "lengths", "scan", "skip_bound", "skipped"]

#: Relative margin the bound keeps below the threshold, for the rounding of the two computations.
SCAN_SLACK = 1e-9

_LENGTHS: dict[int, tuple[NDArray[np.int64], FloatArray]] = {}


def lengths(window: int) -> tuple[NDArray[np.int64], FloatArray]:
    """``j = 1..W`` and ``0.5 j`` as a row ``(1, W)`` (made once per window length)."""
    out = _LENGTHS.get(window)
    if out is None:
        j = np.arange(1, window + 1)
        half = 0.5 * j[None, :]
        j.flags.writeable = half.flags.writeable = False
        out = _LENGTHS[window] = (j, half)
    return out


def scan(
    positions: FloatArray, reference: FloatArray, information: FloatArray, scale: FloatArray
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """The means ``zbar_j`` (B, W, M), the quadratic forms ``(zbar_j - p_ref)^T I (zbar_j - p_ref)``
    (B, W) and the ``llr_j`` (B, W) of ``positions`` (B, W, M, oldest first) against ``reference``
    (B, M), with ``information`` (B, M, M) and the noise ``scale`` (B,)."""
    window = positions.shape[1]
    j, half_j = lengths(window)
    means = np.cumsum(positions[:, ::-1], axis=1) / j[None, :, None]
    offset = means - reference[:, None, :]
    quadratic = np.einsum("bjm,bmk,bjk->bj", offset, information, offset)
    return means, quadratic, half_j * quadratic / scale[:, None]


_NEW = tuple.__new__


class SkipBound(NamedTuple):
    """What one member's last scan leaves for skipping the next ones (see the module docstring).

    Attributes
    ----------
    peaks : tuple of float
        ``a_k`` for ``k = 1, 2, ...`` (``min_samples - 1`` of them).
    since : int
        Samples taken in since the scan (``k``).
    total : tuple of float
        ``S_k``, the sum of their offsets from ``reference`` (M,).
    reference : tuple of float
        ``p_ref`` of the scan (M,).
    information : bytes
        ``I`` of the scan, its bytes (the bound holds only while ``I`` is the same: always for an
        affine map, between breakpoints for piecewise-linear ROC tables).
    rows : tuple of tuple of float
        ``I`` as Python floats.
    source : ndarray or None
        ``I`` itself where it is read-only (an affine map's, the same object at every sample): the
        same object has the same bytes.
    """

    peaks: tuple[float, ...]
    since: int
    total: tuple[float, ...]
    reference: tuple[float, ...]
    information: bytes
    rows: tuple[tuple[float, ...], ...]
    source: FloatArray | None = None


_GRIDS: dict[tuple[int, int], tuple[FloatArray, FloatArray, NDArray[np.bool_]]] = {}


def _grid(filled: int, min_samples: int) -> tuple[FloatArray, FloatArray, NDArray[np.bool_]]:
    """For lengths ``i = 1..filled`` and ``k = 1..min_samples - 1``: ``i`` (filled,),
    ``sqrt(i + k)`` and whether ``i + k >= min_samples`` (both (k, i)), made once per pair."""
    key = (filled, min_samples)
    out = _GRIDS.get(key)
    if out is None:
        i = np.arange(1, filled + 1, dtype=np.float64)
        total = i[None, :] + np.arange(1, min_samples, dtype=np.float64)[:, None]
        out = (i, np.sqrt(total), total >= min_samples)
        for a in out:
            a.flags.writeable = False
        if len(_GRIDS) > 1024:
            _GRIDS.clear()
        _GRIDS[key] = out
    return out


def skip_bound(
    quadratic: FloatArray,
    filled: int,
    min_samples: int,
    reference: FloatArray,
    information: FloatArray,
) -> SkipBound | None:
    """The bound after a scan of one member whose ``quadratic`` forms (W,) hold ``filled`` lengths,
    or None when no later sample could be decided from it (``min_samples`` of 1)."""
    if min_samples < 2:
        return None
    i, roots, counted = _grid(filled, min_samples)
    norms = i * np.sqrt(quadratic[:filled])  # |D_i|_I: the mean's offset times the length
    peaks = np.where(counted, norms / roots, 0.0).max(axis=1)
    m = reference.shape[0]
    return SkipBound(
        tuple(peaks.tolist()),
        0,
        (0.0,) * m,
        tuple(reference.tolist()),
        information.tobytes(),
        tuple(tuple(row) for row in information[0].tolist()),
        None if information.flags.writeable else information,
    )


def skipped(
    bound: SkipBound | None,
    position: list[float],
    information: FloatArray,
    scale: float,
    threshold: float,
    min_samples: int,
) -> SkipBound | None:
    """The bound one sample on, if it shows that no length can pass ``threshold`` at this sample
    (the scan may be skipped), else None (scan). ``position`` is the newest ``z`` (M,)."""
    if bound is None:
        return None
    peaks, since, total, reference, data, rows, source = bound
    if since >= len(peaks):
        return None
    if information is not source and information.tobytes() != data:
        return None
    if len(total) == 2:  # the loop below written out for two controls (the same sums)
        t0 = (total[0] + position[0]) - reference[0]
        t1 = (total[1] + position[1]) - reference[1]
        (a00, a01), (a10, a11) = rows
        norm2 = t0 * (a00 * t0 + a01 * t1) + t1 * (a10 * t0 + a11 * t1)
        total = (t0, t1)
    else:
        total = tuple([(t + z) - r for t, z, r in zip(total, position, reference, strict=True)])
        norm2 = 0.0
        for t, row in zip(total, rows, strict=False):
            s = 0.0  # sum()'s own order: from 0, entry by entry
            for a, b in zip(row, total, strict=False):
                s += a * b
            norm2 += t * s
    reach = peaks[since] + math.sqrt(max(norm2, 0.0) / min_samples)
    if reach * reach >= 2.0 * scale * threshold * (1.0 - SCAN_SLACK):
        return None
    return _NEW(SkipBound, (peaks, since + 1, total, reference, data, rows, source))
