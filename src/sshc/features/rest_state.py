"""The rest model's state, in two forms: ``RestState`` for B members, ``OneRest`` for one.

:class:`RestState` holds B members' rest counts, references and CUSUMs as arrays. For a controller
of one member, :class:`OneRest` holds the same values as Python ints and floats (the CUSUMs'
values, onsets and running mean), keeping as arrays only what the numpy calls of its step read
(the reference, the push test's directions and gain, the posture the hand holds there). Its
CUSUMs share one log of the positions ``z`` of the rest, each CUSUM knowing where in it its onset
is, instead of each adding every sample to a sum of its own: a sum since an onset is formed, in
the same order, only when a CUSUM fires or a reader asks. :func:`one_rest` and
:func:`as_rest_state` convert exactly between the two forms. No step is taken here:
:mod:`sshc.features.rest` steps the batch form, :mod:`sshc.features.rest_one` the one-member
form.
"""

from __future__ import annotations

from operator import add
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from sshc._validate import FloatArray
from sshc.features.rest_cusum import CusumTracks
from sshc.features.rest_noise import OneNoise, RestNoise, as_one_noise, as_rest_noise

__all__ = ["LOG_KEEP", "Bounds", "OneRest", "RestState", "as_rest_state", "logged", "one_rest", "onset_sum"]

IntArray = NDArray[np.int64]

#: The control box and the joint limits as Python floats: lower and upper bounds of each.
Bounds = tuple[list[float], list[float], list[float], list[float]]

#: Positions a log may hold before the oldest onset before it is started again from there.
LOG_KEEP = 2048


class RestState(NamedTuple):
    """The rest model's state of B members.

    Attributes
    ----------
    rest : ndarray of int, shape (B,)
        Samples since the command was last nonzero.
    held : ndarray of int, shape (B,)
        Steps whose estimate was held.
    reference : ndarray, shape (B, M)
        The held position the push test measures displacements from.
    directions : ndarray, shape (B, N, M)
        The push test's directions (:func:`~sshc.features.rest_cusum.push_directions`), set when a
        rest begins.
    gain : ndarray, shape (B, M, N)
        ``C J^T R_f^-1``: a joint-space residual's least-squares position change, set with them.
    sizes : ndarray, shape (B, N)
        With ``per_direction``: each direction's per-sample signal-to-noise ratio, set with them.
    tracks : CusumTracks
    restarts : ndarray of int, shape (B,)
        How many times the push test restarted each member's estimate.
    noise : RestNoise
        The feedback noise measured over the rest (:mod:`sshc.features.rest_noise`).
    """

    rest: IntArray
    held: IntArray
    reference: FloatArray
    directions: FloatArray
    gain: FloatArray
    sizes: FloatArray
    tracks: CusumTracks
    restarts: IntArray
    noise: RestNoise


class OneRest(NamedTuple):
    """The rest model's state of one member: the fields of :class:`RestState` for ``B = 1`` on
    Python numbers, the CUSUMs' sums since their onsets kept as a log.

    CUSUM ``j``'s sum since its onset (``RestState.tracks.onset_sum``) is ``base[j]`` with the
    entries ``onset[j]`` to ``log_end`` of ``log`` added in turn (:func:`onset_sum`), and its count
    ``base_count[j] + log_end - onset[j]``.

    Attributes
    ----------
    rest, held, restarts : int
    reference : ndarray, shape (1, M)
    directions : ndarray, shape (1, N, M)
    gain : ndarray, shape (1, M, N)
    sizes : ndarray, shape (1, N)
    value : list of 2N floats
        The CUSUMs' log-likelihood ratios.
    onset : list of 2N ints
        Where in ``log`` each CUSUM's sum goes on from ``base``.
    base : list of 2N lists of M floats
    base_count : list of 2N floats
    log : list of lists of M floats
        The positions ``z`` tested; the entries before ``log_end`` are this state's (a log is
        appended to in place only by the state at its end, so older states keep theirs).
    log_end : int
    mean_sum : list of M floats
        After a restart, the sum of ``z`` since the onset it restarted from.
    mean_count : float
    noise : OneNoise
        The noise measured over the rest, on Python numbers.
    tuned : tuple of two lists of 2N floats, or None
        Each CUSUM's size (``sizes`` twice, or the settings' single size) and half its square, as
        Python floats (None: not formed yet).
    bounds : tuple of four lists of floats, or None
        The control box's lower and upper bounds (M each) and the joint limits' (N each), as
        Python floats (None: read from the plan).
    posture : ndarray, shape (1, N), or None
        The clipped posture ``G(reference)`` the test measures from (None: not formed since the
        reference last moved).
    held_x : ndarray, shape (1, n), or None
        The filter means whose position and zero velocity slots this member holds: the array the
        last held step left (or the restart made from it), so that a held step that moved nothing
        keeps that array instead of writing a copy.
    """

    rest: int
    held: int
    restarts: int
    reference: FloatArray
    directions: FloatArray
    gain: FloatArray
    sizes: FloatArray
    value: list[float]
    onset: list[int]
    base: list[list[float]]
    base_count: list[float]
    log: list[list[float]]
    log_end: int
    mean_sum: list[float]
    mean_count: float
    noise: OneNoise
    tuned: tuple[list[float], list[float]] | None = None
    bounds: Bounds | None = None
    posture: FloatArray | None = None
    held_x: FloatArray | None = None


def onset_sum(base: list[float], log: list[list[float]], start: int, end: int) -> list[float]:
    """A CUSUM's sum of ``z`` since its onset: ``base`` with the entries ``start`` to ``end`` of
    ``log`` added in turn, as the batch form adds them step by step."""
    total = base
    for z in log[start:end]:
        total = list(map(add, total, z))
    return total


def logged(one: OneRest, z: list[float]) -> tuple[list[list[float]], int, list[int]]:
    """The log, its end and the onsets after ``z`` is appended: in place at the log's end while
    fewer than :data:`LOG_KEEP` entries precede the oldest onset, else in a new log that starts at
    the oldest onset (the onsets moved with it)."""
    log, end, onset = one.log, one.log_end, one.onset
    if end == len(log) and end < LOG_KEEP:
        log.append(z)
        return log, end + 1, onset
    first = min(min(onset), end)
    if end == len(log) and first < LOG_KEEP:
        log.append(z)
        return log, end + 1, onset
    log = log[first:end]
    log.append(z)
    return log, end - first + 1, [j - first for j in onset]


def one_rest(state: RestState, bounds: Bounds | None = None) -> OneRest:
    """The :class:`OneRest` of ``state`` of one member (the same values); ``bounds``: the control
    box and the joint limits, if known."""
    tracks = state.tracks
    sizes = np.array(state.sizes, dtype=np.float64)
    count = tracks.value.shape[1]
    return OneRest(
        rest=int(state.rest[0]),
        held=int(state.held[0]),
        restarts=int(state.restarts[0]),
        reference=np.array(state.reference, dtype=np.float64),
        directions=np.array(state.directions, dtype=np.float64),
        gain=np.array(state.gain, dtype=np.float64),
        sizes=sizes,
        value=tracks.value[0].tolist(),
        onset=[0] * count,
        base=tracks.onset_sum[0].tolist(),
        base_count=tracks.onset_count[0].tolist(),
        log=[],
        log_end=0,
        mean_sum=tracks.mean_sum[0].tolist(),
        mean_count=float(tracks.mean_count[0]),
        noise=as_one_noise(state.noise),
        bounds=bounds,
    )


def as_rest_state(one: OneRest) -> RestState:
    """The :class:`RestState` of the one member that ``one`` holds (the same values)."""
    count = len(one.value)
    sums = [onset_sum(one.base[j], one.log, one.onset[j], one.log_end) for j in range(count)]
    counts = [one.base_count[j] + float(one.log_end - one.onset[j]) for j in range(count)]
    tracks = CusumTracks(
        np.array([one.value], dtype=np.float64),
        np.array([sums], dtype=np.float64).reshape(1, count, one.gain.shape[1]),
        np.array([counts], dtype=np.float64),
        np.array([one.mean_sum], dtype=np.float64),
        np.array([one.mean_count], dtype=np.float64),
    )
    return RestState(
        rest=np.array([one.rest], dtype=np.int64),
        held=np.array([one.held], dtype=np.int64),
        reference=one.reference.copy(),
        directions=one.directions.copy(),
        gain=one.gain.copy(),
        sizes=one.sizes.copy(),
        tracks=tracks,
        restarts=np.array([one.restarts], dtype=np.int64),
        noise=as_rest_noise(one.noise),
    )
