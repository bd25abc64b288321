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
from itertools import chain

import numpy as np
from numpy.typing import NDArray

from sshc._validate import BoolArray, FloatArray
from sshc.estimation.plan import FilterPlan
from sshc.features.base import Step, clip
from sshc.features.evidence import FeedbackPositions
from sshc.features.push_noise import (
    kept_differences,
    measured_noise_scale,
    median_noise_scale,
    pushed_in,
    taken_in,
)
from sshc.features.push_scan import lengths, scan, skip_bound, skipped
from sshc.features.push_state import (
    LOG_LIMIT,
    OneTracks,
    PushTracks,
    appended,
    as_tracks,
    noise_taken_in,
    one_member,
    one_noise_scale,
)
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

    def start(self, plan: FilterPlan, positions: FloatArray) -> PushTracks | OneTracks:
        """Nothing measured, no rest yet (one member: its :class:`OneTracks`)."""
        tracks = initial_push_tracks(self, positions.shape[0], plan.n_controls, plan.n_joints)
        return one_member(tracks) if positions.shape[0] == 1 else tracks

    def restart(self, tracks: PushTracks | OneTracks, step: Step) -> PushTracks | OneTracks:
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
        if isinstance(tracks, OneTracks):  # one member (start's form for B = 1)
            one, moved = _tested_one(
                self,
                tracks,
                x,
                step.evidence_row,
                tuple(step.feedback_row() if feedback is step.feedback else feedback.tolist()[0]),
                step.command_row() if command is step.command else command.tolist()[0],
                r_f,
                plan.control_box,
            )
            if moved is not None:
                x = x.copy()
                x[:, :m] = moved
                step.state = step.state._replace(x=x)
                step.diagnostics["push_restarts"] = np.ones(1, dtype=bool)
                one = one._replace(restarts=one.restarts + 1)
            return one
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

    def settled(self, tracks: PushTracks | OneTracks) -> PushTracks:
        """The tracks as :class:`PushTracks` (one member's, converted: the same values)."""
        if isinstance(tracks, OneTracks):
            return as_tracks(tracks, self.window, self.noise_window + 2)
        return tracks

    @staticmethod
    def summary(tracks: PushTracks | OneTracks) -> dict[str, float]:
        """``push_restarts``: how many times the test restarted an estimate, summed over members."""
        return {"push_restarts": float(np.sum(tracks.restarts))}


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
    if p.shape[0] == 1:  # one member: the one-member form's step, converted back

        def locate() -> tuple[list[float], FloatArray]:
            found = located() if callable(located) else located
            return found.positions.tolist()[0], found.information

        one, moved = _tested_one(
            settings,
            one_member(tracks),
            p,  # the estimate is the whole of p
            locate,
            tuple(feedback.tolist()[0]),
            command.tolist()[0],
            r_f,
            box,
        )
        out = as_tracks(one, settings.window, settings.noise_window + 2)
        return out, p if moved is None else moved, np.array([moved is not None])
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


def _tested_one(
    settings: PushRestart,
    one: OneTracks,
    x: FloatArray,
    locate: Callable[[], tuple[list[float], FloatArray]],
    reading: tuple[float, ...],
    command: list[float],
    r_f: FloatArray,
    box: Box,
) -> tuple[OneTracks, FloatArray | None]:
    """:func:`push_restart` for one member (``x`` its state ``(1, n)``, the estimate its first M
    entries; ``locate`` gives where its feedback puts the hand, M Python floats, and the
    information ``(1, M, M)``; ``reading`` its feedback, NaN where not usable, and ``command`` its
    command, as Python floats): the same decisions on Python numbers, and the scan skipped where
    :mod:`sshc.features.push_scan`'s bound shows that it cannot pass the threshold. Returns the new
    tracks and the position the estimate restarts at (None: no restart)."""
    rest, reference, positions, end, filled, _, _, _, restarts, _, bound, _ = one
    rest += 1
    for v in command:
        if v != 0.0:
            rest = 0
            break
    testing = rest > settings.settle  # else the noise window need not be kept sorted
    span, window = settings.noise_window + 2, settings.window
    readings, read_end, seen, ordered, squares = noise_taken_in(one, reading, span, testing)
    kept: tuple[object, ...]
    if not testing:
        kept = (rest, reference, positions, end, 0, readings, read_end, seen, restarts, None, None, None)
        return _NEW(OneTracks, kept), None
    if rest == settings.settle + 1:
        reference = x[:, : reference.shape[1]].copy()
    z, info = locate()
    if end == len(positions) and end < LOG_LIMIT:  # appended() in place, written out
        positions.append(tuple(z))
        end += 1
    else:
        positions, end = appended(positions, end, window, tuple(z))
    if filled < window:
        filled += 1
    noise = (readings, read_end, seen, restarts)  # the noise's readings and the restarts, as taken in
    kept = (rest, reference, positions, end, filled, *noise, ordered, None, squares)
    if filled < settings.min_samples:  # too few samples to test yet
        return _NEW(OneTracks, kept), None
    scale = median_noise_scale(ordered, span - 2, r_f)
    if scale is None:
        ordered, squares, scale = one_noise_scale(_NEW(OneTracks, kept), r_f, window, span)
    bound = skipped(bound, z, info, scale, settings.threshold, settings.min_samples)
    if bound is None:
        # The window as one (1, W, M) array, its floats read in one pass.
        zs = np.fromiter(chain.from_iterable(positions[end - window : end]), np.float64, len(z) * window)
        zs = zs.reshape(1, window, len(z))
        means, quadratic, llr = scan(zs, reference, info, np.array([scale]))
        lo = settings.min_samples - 1  # the usable lengths are min_samples..count: the first largest
        best = lo + int(np.argmax(llr[0, lo:filled]))
        if llr[0, best] > settings.threshold:
            moved = clip(box, means[:, best])
            kept = (rest, moved, positions, end, 0, *noise, ordered, None, squares)
            return _NEW(OneTracks, kept), moved
        bound = skip_bound(quadratic[0], filled, settings.min_samples, reference[0], info)
    kept = (rest, reference, positions, end, filled, *noise, ordered, bound, squares)
    return _NEW(OneTracks, kept), None


_NEW = tuple.__new__
