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

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from sshc._validate import BoolArray, FloatArray
from sshc.estimation.plan import FilterPlan
from sshc.features.base import Step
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

    threshold: float = 16.0
    min_samples: int = 10
    window: int = 60
    settle: int = 10
    noise_window: int = 300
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
        usable = step.usable_feedback()
        feedback = np.where(usable, step.feedback, np.nan)
        command = np.where(np.isfinite(step.command), step.command, 0.0)
        r_f = plan.r_f[step.state.group_param[step.state.group]]
        x = step.state.x
        tracks, moved_to, restarted = push_restart(
            self, tracks, x[:, :m], step.evidence(), feedback, command, r_f, plan.synergy.control_box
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


def _median(values: FloatArray) -> FloatArray:
    """The median of each row of ``values`` (B, K), as :func:`numpy.median` computes it."""
    k = values.shape[1]
    h = k // 2
    if k % 2:
        return np.partition(values, h, axis=1)[:, h]
    part = np.partition(values, (h - 1, h), axis=1)
    return (part[:, h - 1] + part[:, h]) / 2.0


def measured_noise_scale(tracks: PushTracks, r_f: FloatArray, minimum_samples: int = 20) -> FloatArray:
    """The measured feedback noise variance over ``R_f``'s mean variance, (B,): 1 until
    ``minimum_samples`` second differences are in, then the median estimate (at least 1e-6).

    NaN (missing) and exactly zero (held or stuck readings) second differences are left out; a
    member with none left (a noise-free plant at rest) gets the floor."""
    assumed = np.einsum("bnn->b", r_f) / r_f.shape[1]
    k = tracks.second_differences.shape[1]
    median = np.ones(tracks.filled.shape[0])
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
    located: FeedbackPositions,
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
    located : FeedbackPositions
        Where this step's feedback puts the hand
        (:func:`~sshc.estimation.manifold.feedback_positions` from ``p``).
    feedback : ndarray, shape (B, N)
    command : ndarray, shape (B, M)
    r_f : ndarray, shape (B, N, N)

    Returns
    -------
    (PushTracks, ndarray of shape (B, M), ndarray of bool of shape (B,))
        The new tracks, the positions and which members restarted.
    """
    size = p.shape[0]
    # The feedback noise, measured all the time.
    everyone = np.ones(size, dtype=bool)
    history = _pushed_in(tracks.feedback, feedback, everyone)
    seen = np.minimum(tracks.seen + 1, 3)
    d2 = (history[:, 2] - 2.0 * history[:, 1] + history[:, 0]) ** 2
    # A reading equal bit for bit to the one before is a held or stuck value, not a new sample of
    # the noise: no second difference is formed across it.
    fresh = (history[:, 2] != history[:, 1]) & (history[:, 1] != history[:, 0])
    d2 = np.where(fresh, d2, np.nan)
    have = seen >= 3
    second = _pushed_in(tracks.second_differences, d2, have)
    filled = np.where(have, np.minimum(tracks.filled + 1, second.shape[1]), tracks.filled)
    tracks = tracks._replace(feedback=history, seen=seen, second_differences=second, filled=filled)

    at_rest = ~np.any(command != 0.0, axis=1)
    rest = np.where(at_rest, tracks.rest + 1, 0)
    testing = at_rest & (rest > settings.settle)
    starting = testing & (rest == settings.settle + 1)
    reference = np.where(starting[:, None], p, tracks.reference)
    count = np.where(testing, tracks.n_positions, 0)
    restarted = np.zeros(size, dtype=bool)
    if not testing.any():
        return tracks._replace(rest=rest, reference=reference, n_positions=count), p, restarted

    scale = measured_noise_scale(tracks, r_f)
    info = located.information
    positions = _pushed_in(tracks.positions, located.positions, testing)
    count = np.where(testing, np.minimum(count + 1, positions.shape[1]), 0)

    # zbar_j for the last j = 1..W samples, and the log-likelihood ratio of each.
    newest_first = positions[:, ::-1]
    j = np.arange(1, positions.shape[1] + 1)
    means = np.cumsum(newest_first, axis=1) / j[None, :, None]
    offset = means - reference[:, None, :]
    llr = 0.5 * j[None, :] * np.einsum("bjm,bmk,bjk->bj", offset, info, offset) / scale[:, None]
    usable = (j[None, :] >= settings.min_samples) & (j[None, :] <= count[:, None]) & testing[:, None]
    llr = np.where(usable, llr, -np.inf)
    best = np.argmax(llr, axis=1)
    restarted = llr[np.arange(size), best] > settings.threshold
    if restarted.any():
        moved = box.clip(means[np.arange(size), best])
        p = np.where(restarted[:, None], moved, p)
        reference = np.where(restarted[:, None], p, reference)
        count = np.where(restarted, 0, count)
    return (
        tracks._replace(rest=rest, reference=reference, positions=positions, n_positions=count),
        p,
        restarted,
    )
