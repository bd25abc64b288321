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

from collections.abc import Callable
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from sshc._validate import BoolArray, FloatArray
from sshc.estimation.plan import FilterPlan
from sshc.features.base import Step, clip, replaced
from sshc.features.evidence import FeedbackPositions
from sshc.features.push_noise import (
    kept_differences,
    measured_noise_scale,
    pushed_in,
    second_differences_of,
    sorted_noise_scale,
    sorted_window,
    taken_in,
)
from sshc.features.push_scan import SkipBound, lengths, scan, skip_bound, skipped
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
        if restarted is not _NOT_RESTARTED and restarted.any():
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


def initial_push_tracks(settings: PushRestart, size: int, n_controls: int, n_joints: int) -> PushTracks:
    """B members at the start: no rest, nothing measured."""
    zeros = np.zeros(size, dtype=np.int64)
    return PushTracks(
        rest=zeros,
        reference=np.zeros((size, n_controls)),
        positions=np.zeros((size, settings.window, n_controls)),
        n_positions=zeros.copy(),
        feedback=np.zeros((size, settings.noise_window + 2, n_joints)),
        seen=zeros.copy(),
        restarts=zeros.copy(),
    )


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
    tracks = taken_in(tracks, feedback)  # the feedback noise, measured all the time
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
    if p.shape[0] == 1:
        return _tested_one(settings, tracks, p, located, command, r_f, box)
    size = p.shape[0]
    at_rest = ~np.any(command != 0.0, axis=1)
    rest = np.where(at_rest, tracks.rest + 1, 0)
    testing = at_rest & (rest > settings.settle)
    starting = testing & (rest == settings.settle + 1)
    reference = np.where(starting[:, None], p, tracks.reference)
    count = np.where(testing, tracks.n_positions, 0)
    restarted = np.zeros(size, dtype=bool)
    if not testing.any():
        tracks = kept_differences(tracks, False)
        return tracks._replace(rest=rest, reference=reference, n_positions=count), p, restarted
    tracks = kept_differences(tracks, True)  # read at every step while members test
    if callable(located):
        located = located()
    window = tracks.positions.shape[1]
    positions = pushed_in(tracks.positions, located.positions, testing)
    count = np.where(testing, np.minimum(count + 1, window), 0)
    scale = measured_noise_scale(tracks, r_f)
    means, _, llr = scan(positions, reference, located.information, scale)
    j, _ = lengths(window)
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


_NOT_RESTARTED = np.zeros(1, dtype=bool)
_NOT_RESTARTED.flags.writeable = False
#: One member's zero count (of ``rest`` and ``n_positions``), shared: the counts are never written.
_NO_COUNT = np.zeros(1, dtype=np.int64)
_NO_COUNT.flags.writeable = False


def _tested_one(
    settings: PushRestart,
    tracks: PushTracks,
    p: FloatArray,
    located: FeedbackPositions | Callable[[], FeedbackPositions],
    command: FloatArray,
    r_f: FloatArray,
    box: Box,
) -> tuple[PushTracks, FloatArray, BoolArray]:
    """:func:`_tested` for one member: the same decisions on Python numbers, and the scan skipped
    where :mod:`sshc.features.push_scan`'s bound shows that it cannot pass the threshold."""
    rest_now = int(tracks.rest[0]) + 1
    for v in command[0].tolist():
        if v != 0.0:
            rest_now = 0
            break
    if (
        rest_now == 0
        and tracks.rest is tracks.n_positions is _NO_COUNT
        and tracks.bound is tracks.ordered is None
    ):
        return tracks, p, _NOT_RESTARTED  # moving on: nothing to reset
    rest = _NO_COUNT if rest_now == 0 else np.array([rest_now])
    if rest_now <= settings.settle:  # not testing: the noise window need not be kept sorted
        return (
            tracks._replace(rest=rest, n_positions=_NO_COUNT, bound=None, ordered=None),
            p,
            _NOT_RESTARTED,
        )
    reference = p.copy() if rest_now == settings.settle + 1 else tracks.reference
    if callable(located):
        located = located()
    window = tracks.positions.shape[1]
    positions = np.concatenate([tracks.positions[:, 1:], located.positions[:, None]], axis=1)
    filled = min(int(tracks.n_positions[0]) + 1, window)
    count = np.array([filled])
    if filled < settings.min_samples:  # too few samples to test yet
        out = tracks._replace(
            rest=rest, reference=reference, positions=positions, n_positions=count, bound=None
        )
        return out, p, _NOT_RESTARTED
    tracks = sorted_window(tracks)
    one = sorted_noise_scale(tracks, r_f)  # a Python float where the window is kept sorted
    scale = None
    if one is None:
        scale = measured_noise_scale(tracks, r_f)
        one = float(scale[0])
    info = located.information
    bound = skipped(
        tracks.bound,
        located.positions[0].tolist(),
        info,
        one,
        settings.threshold,
        settings.min_samples,
    )
    if bound is None:
        means, quadratic, llr = scan(positions, reference, info, np.array([one]) if scale is None else scale)
        lo = settings.min_samples - 1  # the usable lengths are min_samples..count: the first largest
        best = lo + int(np.argmax(llr[0, lo:filled]))
        if llr[0, best] > settings.threshold:
            p = clip(box, means[:, best])
            out = tracks._replace(
                rest=rest,
                reference=p,
                positions=positions,
                n_positions=np.zeros(1, dtype=np.int64),
                bound=None,
            )
            return out, p, np.ones(1, dtype=bool)
        bound = skip_bound(quadratic[0], filled, settings.min_samples, reference[0], info)
    kept = {"rest": rest, "reference": reference, "positions": positions, "n_positions": count}
    return replaced(tracks, bound=bound, **kept), p, _NOT_RESTARTED
