"""Was the hand moved while the user rested? A displacement test at rest, and a restart where it went.

Compliance along the synergy manifold means: when the environment moves the hand and the user is
not commanding, the hand should stay where it was put. The SSHC yields through ``Q_p`` alone, at a
rate set by the feedback noise: in the paper's noise it keeps about half of a 1 s push. This module
adds the evidence a fixed gain cannot weigh, the persistence of a displacement:

- while the command has been zero for ``settle`` samples (the servo has come to rest), every
  feedback sample is turned into the control-space position ``z_k`` where it puts the hand
  (:mod:`sshc.features.evidence`, on the rows the filter uses);
- against the reference ``p_ref`` (the estimate when the rest began, or after the last restart) it
  tests, over the last ``window`` samples, the hypothesis that the hand has been at a new position
  since ``j`` samples ago: the generalised likelihood ratio
  ``max_j  j/2 (zbar_j - p_ref)^T (J^T R^-1 J) (zbar_j - p_ref)``, ``j >= min_samples``;
- above ``threshold`` the estimate restarts at ``zbar_j`` (inside the control box) and the test
  starts again from there.

``R`` is ``R_f`` scaled to the feedback noise *measured* from the feedback itself, so that the test
knows how much a displacement stands out: the median of the squared second differences of the
joint feedback over ``noise_window`` samples, divided by ``6 * 0.4549`` (a white-noise sample's
second difference has variance ``6 sigma^2``, and 0.4549 is the median of chi-square with one
degree of freedom). The median ignores the few large differences that a push or a contact
produces. Missing and rejected readings are left out, and so is every second difference across a reading
equal bit for bit to the one before it: a reading held at its last value or a stuck sensor repeats
itself, which analogue noise never does, and counting those differences would make the noise look
smaller than it is. Noise-free, a displacement is certain at once; under the paper's noise a 0.3 push of
one finger needs most of a second.

With a command the test is off: a commanded hand that meets resistance is a stall
(:mod:`sshc.estimation.stall`), not a push. Pure functions, batch-first (``B`` members).
"""

from __future__ import annotations

import bisect
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from sshc._validate import BoolArray, FloatArray
from sshc.estimation.plan import FilterPlan
from sshc.features.base import Step, clip
from sshc.features.evidence import FeedbackPositions
from sshc.synergy.base import Box

__all__ = ["PushRestart", "PushTracks", "initial_push_tracks", "measured_noise_scale", "push_restart"]

IntArray = NDArray[np.int64]
#: Median of the chi-square distribution with one degree of freedom.
_CHI2_1_MEDIAN = 0.45493642311957283


@dataclass(frozen=True)
class PushRestart:
    """Settings of the displacement test at rest.

    Parameters
    ----------
    threshold : float
        Generalised log-likelihood ratio above which the hand counts as moved.
    min_samples, window : int
        Fewest and most recent samples a displacement is tested over.
    settle : int
        Samples of zero command before the test starts (the servo's box-car and the loop delays).
    noise_window : int
        Samples of second differences the feedback noise is measured over.
    """

    threshold: float = 12.0
    min_samples: int = 10
    window: int = 60
    settle: int = 10
    noise_window: int = 100
    name = "push_restart"

    def __post_init__(self) -> None:
        if isinstance(self.threshold, bool) or not isinstance(self.threshold, (int, float, np.floating)):
            raise ValueError(f"threshold: expected a real number, got {self.threshold!r}")
        if not (np.isfinite(self.threshold) and self.threshold > 0.0):
            raise ValueError(f"threshold: must be a finite number > 0, got {self.threshold!r}")
        for name in ("min_samples", "window", "settle", "noise_window"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"{name}: must be an integer >= 1, got {value!r}")
        if self.min_samples > self.window:
            raise ValueError(f"min_samples: must not exceed window ({self.window}), got {self.min_samples}")

    def start(self, plan: FilterPlan, positions: FloatArray) -> PushTracks:
        """Nothing measured, no rest yet."""
        return initial_push_tracks(self, positions.shape[0], plan.n_controls, plan.n_joints)

    def restart(self, tracks: PushTracks, step: Step) -> PushTracks:
        """Test whether the resting hand was moved; restart the estimate where it went."""
        plan, m = step.plan, step.plan.n_controls
        if step.feedback_finite and step.feedback_valid is None:
            feedback = step.feedback  # every row usable
        else:
            feedback = np.where(step.usable_feedback(), step.feedback, np.nan)
        command = (
            step.command if step.command_finite else np.where(np.isfinite(step.command), step.command, 0.0)
        )
        state = step.state
        # One parameter set: every member's R_f is the plan's (broadcast over members).
        r_f = plan.r_f if plan.size == 1 else plan.r_f[state.group_param[state.group]]
        x = state.x
        tracks, moved_to, restarted = push_restart(
            self, tracks, x[:, :m], step.evidence, feedback, command, r_f, plan.control_box
        )
        if restarted.any():
            x = x.copy()
            x[:, :m] = moved_to
            step.state = step.state._replace(x=x)
            step.diagnostics["push_restarts"] = restarted
            tracks = tracks._replace(restarts=tracks.restarts + restarted)
        return tracks

    @staticmethod
    def summary(tracks: PushTracks) -> dict[str, float]:
        """``push_restarts``: how many times the test restarted an estimate, summed over members."""
        return {"push_restarts": float(tracks.restarts.sum())}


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
    feedback : ndarray, shape (B, 3, N)
        The last three feedback vectors, oldest first (``seen`` of them valid).
    seen : ndarray of int, shape (B,)
    second_differences : ndarray, shape (B, K, N)
        Squared second differences of the feedback, oldest first (``filled`` rows valid).
    filled : ndarray of int, shape (B,)
    restarts : ndarray of int, shape (B,)
        How many times each member's estimate was restarted.
    """

    rest: IntArray
    reference: FloatArray
    positions: FloatArray
    n_positions: IntArray
    feedback: FloatArray
    seen: IntArray
    second_differences: FloatArray
    filled: IntArray
    restarts: IntArray
    #: Every member has seen three readings and filled its window of second differences.
    full: bool = False
    #: With one member and a full window: its usable second differences (positive, not NaN),
    #: sorted, so that the median is read off (never modified once in a state; None otherwise).
    ordered: list[float] | None = None


def initial_push_tracks(settings: PushRestart, size: int, n_controls: int, n_joints: int) -> PushTracks:
    """B members at the start: no rest, nothing measured."""
    zeros = np.zeros(size, dtype=np.int64)
    return PushTracks(
        rest=zeros,
        reference=np.zeros((size, n_controls)),
        positions=np.zeros((size, settings.window, n_controls)),
        n_positions=zeros.copy(),
        feedback=np.zeros((size, 3, n_joints)),
        seen=zeros.copy(),
        second_differences=np.zeros((size, settings.noise_window, n_joints)),
        filled=zeros.copy(),
        restarts=zeros.copy(),
    )


def _pushed_in(buffer: FloatArray, value: FloatArray, rows: BoolArray) -> FloatArray:
    # Append `value` (B, ...) as the newest row of `buffer` (B, L, ...) where `rows`.
    shifted = np.concatenate([buffer[:, 1:], value[:, None]], axis=1)
    if rows.all():
        return shifted
    return np.where(rows.reshape((-1,) + (1,) * (buffer.ndim - 1)), shifted, buffer)


_LENGTHS: dict[int, tuple[NDArray[np.int64], FloatArray]] = {}


def _lengths(window: int) -> tuple[NDArray[np.int64], FloatArray]:
    """``j = 1..W`` and ``0.5 j`` as a row ``(1, W)`` (made once per window length)."""
    out = _LENGTHS.get(window)
    if out is None:
        j = np.arange(1, window + 1)
        half = 0.5 * j[None, :]
        j.flags.writeable = half.flags.writeable = False
        out = _LENGTHS[window] = (j, half)
    return out


def _median(values: FloatArray) -> FloatArray:
    """The median of each row of ``values`` (B, K), as :func:`numpy.median` computes it."""
    k = values.shape[1]
    h = k // 2
    if k % 2:
        return np.partition(values, h, axis=1)[:, h]
    part = np.partition(values, (h - 1, h), axis=1)
    return (part[:, h - 1] + part[:, h]) / 2.0


_ASSUMED: dict[int, tuple[FloatArray, FloatArray]] = {}


def _assumed_variance(r_f: FloatArray) -> FloatArray:
    """``R_f``'s mean variance per member, (B,) (remembered for the plan's read-only arrays)."""
    entry = _ASSUMED.get(id(r_f))
    if entry is not None and entry[0] is r_f:
        return entry[1]
    assumed = np.einsum("bnn->b", r_f) / r_f.shape[1]
    if not r_f.flags.writeable:
        if len(_ASSUMED) > 64:
            _ASSUMED.clear()
        _ASSUMED[id(r_f)] = (r_f, assumed)
    return assumed


def measured_noise_scale(tracks: PushTracks, r_f: FloatArray, minimum_samples: int = 20) -> FloatArray:
    """The measured feedback noise variance over ``R_f``'s mean variance, (B,): 1 until
    ``minimum_samples`` second differences are in, then the median estimate (at least 1e-6).

    ``r_f`` is ``(B, N, N)``, or ``(1, N, N)`` for one shared by every member. NaN (missing) and
    exactly zero (held or stuck readings) second differences are left out; a member with none
    left (a noise-free plant at rest) gets the floor."""
    assumed = _assumed_variance(r_f)
    size = tracks.filled.shape[0]
    k = tracks.second_differences.shape[1]
    if tracks.ordered is not None and k >= minimum_samples:  # one member: its sorted window
        ordered, n = tracks.ordered, len(tracks.ordered)
        h = n // 2
        middle = 0.0 if n == 0 else ordered[h] if n % 2 else (ordered[h - 1] + ordered[h]) / 2.0
        return np.array([max(middle / (6.0 * _CHI2_1_MEDIAN) / float(assumed[0]), 1e-6)])
    if tracks.full and k >= minimum_samples:  # every member's window full: one slice, no copy
        values = tracks.second_differences.reshape(size, -1)
        usable = values > 0.0  # False for NaN too
        if usable.all():
            median = _median(values)
        else:
            median = np.array(
                [np.median(v[u]) if u.any() else 0.0 for v, u in zip(values, usable, strict=True)]
            )
        return np.maximum(median / (6.0 * _CHI2_1_MEDIAN) / assumed, 1e-6)
    median = np.ones(size)
    # Members that have seen as many samples share one slice (in batched trials, all of them).
    first = int(tracks.filled[0])
    groups = [first] if (tracks.filled == first).all() else np.unique(tracks.filled)
    for filled in groups:
        if filled == 0:
            continue
        rows = tracks.filled == filled
        values = tracks.second_differences[rows, k - int(filled) :].reshape(int(rows.sum()), -1)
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
    measured = median / (6.0 * _CHI2_1_MEDIAN)
    scale = np.maximum(measured / assumed, 1e-6)
    return np.where(tracks.filled >= minimum_samples, scale, 1.0)


def push_restart(
    settings: PushRestart,
    tracks: PushTracks,
    p: FloatArray,
    located: FeedbackPositions | Callable[[], FeedbackPositions],
    feedback: FloatArray,
    command: FloatArray,
    r_f: FloatArray,
    box: Box,
) -> tuple[PushTracks, FloatArray, BoolArray]:
    """One step of the test: take in ``p'_f`` and ``v_c``; restart ``p`` where the hand was moved.

    Parameters
    ----------
    p : ndarray, shape (B, M)
        The filter's estimate before this step.
    located : FeedbackPositions, or a callable returning it
        Where this step's feedback puts the hand
        (:func:`~sshc.features.evidence.feedback_evidence` from ``p``); a callable is called only
        when some member is testing.
    feedback : ndarray, shape (B, N)
    command : ndarray, shape (B, M)
    r_f : ndarray, shape (B, N, N) or (1, N, N)

    Returns
    -------
    (PushTracks, ndarray of shape (B, M), ndarray of bool of shape (B,))
        The new tracks, the positions and which members restarted.
    """
    size = p.shape[0]
    # The feedback noise, measured all the time.
    history = np.concatenate([tracks.feedback[:, 1:], feedback[:, None]], axis=1)
    # A reading equal bit for bit to the one before is a held or stuck value, not a new sample of
    # the noise: no second difference is formed across it.
    if tracks.ordered is not None:  # one member, window full: keep its usable values sorted
        # The same arithmetic on Python floats (the square as a product: the same rounding).
        values = [
            (c - 2.0 * b + a) * (c - 2.0 * b + a) if c != b and b != a else math.nan
            for a, b, c in zip(
                tracks.feedback[0, 1].tolist(),
                tracks.feedback[0, 2].tolist(),
                feedback[0].tolist(),
                strict=True,
            )
        ]
        ordered = tracks.ordered.copy()
        for value in tracks.second_differences[0, 0].tolist():  # leaving the window
            if value > 0.0:
                del ordered[bisect.bisect_left(ordered, value)]
        for value in values:
            if value > 0.0:
                bisect.insort(ordered, value)
        second = np.concatenate([tracks.second_differences[:, 1:], np.array(values)[None, None]], axis=1)
        tracks = tracks._replace(feedback=history, second_differences=second, ordered=ordered)
        return _tested(settings, tracks, p, located, command, r_f, box)
    newest, middle, oldest = history[:, 2], history[:, 1], history[:, 0]
    d2 = (newest - 2.0 * middle + oldest) ** 2
    fresh = (newest != middle) & (middle != oldest)
    d2 = np.where(fresh, d2, np.nan)
    if tracks.full:  # every member has seen three readings and its window is full
        second = np.concatenate([tracks.second_differences[:, 1:], d2[:, None]], axis=1)
        tracks = tracks._replace(feedback=history, second_differences=second)
    else:
        seen = np.minimum(tracks.seen + 1, 3)
        have = seen >= 3
        second = _pushed_in(tracks.second_differences, d2, have)
        filled = np.where(have, np.minimum(tracks.filled + 1, second.shape[1]), tracks.filled)
        full = bool(np.all(filled == second.shape[1]))
        window = sorted(v for v in second[0].ravel().tolist() if v > 0.0) if full and size == 1 else None
        tracks = tracks._replace(
            feedback=history, seen=seen, second_differences=second, filled=filled, full=full, ordered=window
        )
    return _tested(settings, tracks, p, located, command, r_f, box)


def _tested(
    settings: PushRestart,
    tracks: PushTracks,
    p: FloatArray,
    located: FeedbackPositions | Callable[[], FeedbackPositions],
    command: FloatArray,
    r_f: FloatArray,
    box: Box,
) -> tuple[PushTracks, FloatArray, BoolArray]:
    """The displacement test of :func:`push_restart`, once the noise has taken this sample in."""
    size = p.shape[0]
    if size == 1:  # one member: the same decisions on Python numbers
        moving = any(v != 0.0 for v in command[0].tolist())
        rest_now = 0 if moving else int(tracks.rest[0]) + 1
        testing_now = rest_now > settings.settle
        rest = np.array([rest_now])
        restarted = np.zeros(1, dtype=bool)
        if not testing_now:
            count = np.zeros(1, dtype=np.int64)
            return tracks._replace(rest=rest, n_positions=count), p, restarted
        testing = np.ones(1, dtype=bool)
        reference = p.copy() if rest_now == settings.settle + 1 else tracks.reference
        count = tracks.n_positions
    else:
        at_rest = ~np.any(command != 0.0, axis=1)
        rest = np.where(at_rest, tracks.rest + 1, 0)
        testing = at_rest & (rest > settings.settle)
        starting = testing & (rest == settings.settle + 1)
        reference = np.where(starting[:, None], p, tracks.reference)
        count = np.where(testing, tracks.n_positions, 0)
        restarted = np.zeros(size, dtype=bool)
        if not testing.any():
            return tracks._replace(rest=rest, reference=reference, n_positions=count), p, restarted

    if callable(located):
        located = located()
    window = tracks.positions.shape[1]
    if size == 1:  # one member, testing: the same numbers with fewer calls
        positions = np.concatenate([tracks.positions[:, 1:], located.positions[:, None]], axis=1)
        filled = min(int(count[0]) + 1, window)
        count = np.array([filled])
        if filled < settings.min_samples:  # too few samples to test yet
            out = tracks._replace(rest=rest, reference=reference, positions=positions, n_positions=count)
            return out, p, restarted
    else:
        positions = _pushed_in(tracks.positions, located.positions, testing)
        count = np.where(testing, np.minimum(count + 1, window), 0)
    scale = measured_noise_scale(tracks, r_f)
    info = located.information

    # zbar_j for the last j = 1..W samples, and the log-likelihood ratio of each.
    newest_first = positions[:, ::-1]
    j, half_j = _lengths(window)
    means = np.cumsum(newest_first, axis=1) / j[None, :, None]
    offset = means - reference[:, None, :]
    llr = half_j * np.einsum("bjm,bmk,bjk->bj", offset, info, offset) / scale[:, None]
    if size == 1:  # the usable lengths are min_samples..count: the first largest of those
        lo = settings.min_samples - 1
        best = np.array([lo + int(np.argmax(llr[0, lo:filled]))])
    else:
        usable = (j[None, :] >= settings.min_samples) & (j[None, :] <= count[:, None]) & testing[:, None]
        llr = np.where(usable, llr, -np.inf)
        best = np.argmax(llr, axis=1)
    restarted = llr[np.arange(size), best] > settings.threshold
    if restarted.any():
        moved = clip(box, means[np.arange(size), best])
        p = np.where(restarted[:, None], moved, p)
        reference = np.where(restarted[:, None], p, reference)
        count = np.where(restarted, 0, count)
    return (
        tracks._replace(rest=rest, reference=reference, positions=positions, n_positions=count),
        p,
        restarted,
    )
