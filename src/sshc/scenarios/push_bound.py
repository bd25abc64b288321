"""The best push detection any observer can reach from the same feedback, and what it retains.

A push at rest displaces the hand by ``size`` along a unit joint direction ``d`` for ``n`` samples.
Seen through the feedback on the synergy manifold (the weighted least-squares position of each
sample, :mod:`sshc.features.evidence`), with white Gaussian noise ``R = sigma^2 I``, the push is a
known signal of per-sample signal-to-noise ratio

    snr = size sqrt(w) / sigma,     w = d^T J (J^T J)^-1 J^T d

(``w`` = 1 for a push inside the manifold). Two references follow from it:

- :func:`detection_bound`, analytic: any detector whose false alarms at rest come at ``F`` per
  minute fires during a given ``n``-sample window of no push with probability at most
  ``alpha = F n dt / 60`` (the expected number of alarms in it); by Neyman-Pearson, no test of
  that size detects the push in that window with probability above
  ``Phi(d' - Phi^-1(1 - alpha))``, ``d' = snr sqrt(n)``: the bound even for an observer told the
  push's size, direction and onset.
- :func:`bayes_push_observer`, simulated: a detector-then-estimator that is told the push's size
  and direction but not its onset. Page's CUSUM of the log-likelihood ratio (the optimal
  sequential test for a change of known size; one for each sign) fires above a threshold; the
  hand is then commanded to the mean of the feedback since the onset the CUSUM estimates (its
  last zero), and that mean keeps absorbing the samples that follow, a position held with no
  process noise. Without a
  push, its false alarms are what it pays in wander.

Everything is in units of ``sigma / sqrt(w)`` along ``d``: pure functions of ``snr`` and sample
counts, batch-first, explicit randomness. The servo's box-car and the feedback delay are left
out (they shift the evidence in time and add nothing to it).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike
from scipy.special import ndtr, ndtri

from sshc._validate import FloatArray, as_positive, as_vector
from sshc.synergy.base import SynergyMap

__all__ = [
    "ObserverRuns",
    "at_false_alarm_rate",
    "bayes_push_observer",
    "detection_bound",
    "known_onset_detection",
    "push_snr",
]


def push_snr(
    synergy: SynergyMap, direction: ArrayLike, size: float, noise_sd: float, at: ArrayLike | None = None
) -> float:
    """Per-sample signal-to-noise ratio of a push of ``size`` along unit ``direction`` (N,), seen on
    the manifold at ``at`` (M,; default the control box's centre) under feedback noise ``noise_sd``."""
    n = synergy.n_joints
    d = as_vector("direction", direction, n)
    norm = float(np.linalg.norm(d))
    if norm == 0.0:
        raise ValueError("direction: must be nonzero")
    d = d / norm
    as_positive("size", size)
    as_positive("noise_sd", noise_sd)
    box = synergy.control_box
    p = (box.lower + box.upper) / 2.0 if at is None else as_vector("at", at, synergy.n_controls)
    jac = np.asarray(synergy.jacobian(p), dtype=np.float64)
    # Projection of d onto the column space of J, by least squares (no explicit inverse).
    coef, *_ = np.linalg.lstsq(jac, d, rcond=None)
    w = float(np.dot(jac @ coef, d))
    return float(size) * math.sqrt(max(w, 0.0)) / float(noise_sd)


def known_onset_detection(d_prime: ArrayLike, alpha: ArrayLike) -> FloatArray:
    """Power ``Phi(d' - Phi^-1(1 - alpha))`` of the Neyman-Pearson test of size ``alpha`` for a
    known signal of detectability ``d'`` in white Gaussian noise (broadcast)."""
    a = np.clip(np.asarray(alpha, dtype=np.float64), 0.0, 1.0)
    d = np.asarray(d_prime, dtype=np.float64)
    with np.errstate(divide="ignore"):
        return np.asarray(ndtr(d - ndtri(1.0 - a)))


def detection_bound(
    snr: float, samples: int, false_alarms_per_minute: ArrayLike, dt: float = 0.02
) -> FloatArray:
    """The highest probability of detecting, within its ``samples`` samples, a push of per-sample
    ``snr`` that any detector with ``false_alarms_per_minute`` (broadcast) at rest can reach."""
    if samples < 1:
        raise ValueError(f"samples: must be >= 1, got {samples!r}")
    as_positive("dt", dt)
    rate = np.asarray(false_alarms_per_minute, dtype=np.float64)
    if np.any(rate < 0.0):
        raise ValueError("false_alarms_per_minute: must be >= 0")
    alpha = np.minimum(rate * samples * dt / 60.0, 1.0)
    return known_onset_detection(snr * math.sqrt(samples), alpha)


class ObserverRuns(NamedTuple):
    """Per (threshold, trial) results of :func:`bayes_push_observer`, arrays of shape (H, B).

    ``detected``: an alarm during the push; ``false_alarms``: alarms outside it; ``retained``: the
    commanded displacement from where the push found the hand over the push's, averaged over
    ``retain_window``; ``drift_rms``: RMS
    over the run of the commanded displacement, in units of the push (multiply by the push's size
    for the joint-space distance along its direction).
    """

    detected: np.ndarray
    false_alarms: np.ndarray
    retained: FloatArray
    drift_rms: FloatArray


def bayes_push_observer(
    snr: float,
    thresholds: ArrayLike,
    *,
    trials: int,
    n_steps: int,
    push: tuple[int, int] | None,
    seed: int | np.random.Generator,
    retain_window: tuple[int, int] | None = None,
) -> ObserverRuns:
    """Run the CUSUM detector-then-estimator for each threshold (H,) over ``trials`` runs of
    ``n_steps`` samples; the push holds the hand displaced by ``snr`` from where it found it over
    samples ``push = (start, stop)`` (None: no push). All thresholds see the same noise.

    ``retain_window = (start, stop)`` samples (default the last 10) is where ``retained`` is read.
    """
    h = np.asarray(thresholds, dtype=np.float64).reshape(-1, 1)
    if h.size == 0 or np.any(~np.isfinite(h)) or np.any(h <= 0.0):
        raise ValueError("thresholds: must be finite numbers > 0")
    as_positive("snr", snr)
    if trials < 1 or n_steps < 1:
        raise ValueError(f"trials, n_steps: must be >= 1, got {trials!r}, {n_steps!r}")
    if push is not None and not 0 <= push[0] < push[1] <= n_steps:
        raise ValueError(f"push: expected 0 <= start < stop <= {n_steps}, got {push!r}")
    lo, hi = retain_window if retain_window is not None else (max(n_steps - 10, 0), n_steps)
    if not 0 <= lo < hi <= n_steps:
        raise ValueError(f"retain_window: expected 0 <= start < stop <= {n_steps}, got {retain_window!r}")
    rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
    noise = rng.standard_normal((n_steps, trials))
    shape = (h.shape[0], trials)
    r = np.zeros(shape)  # commanded displacement
    # Two CUSUMs (a push either way), each with the feedback since its last zero: its onset.
    s = np.zeros((2, *shape))
    onset_sum, onset_n = np.zeros((2, *shape)), np.zeros((2, *shape))
    seg_sum, seg_n = np.zeros(shape), np.zeros(shape)  # feedback since the last restart
    held = np.zeros(shape, dtype=bool)  # False: the reference is the known start, exactly
    detected = np.zeros(shape, dtype=bool)
    false_alarms = np.zeros(shape, dtype=np.int64)
    square_sum, retain_sum = np.zeros(shape), np.zeros(shape)
    sign = np.array([1.0, -1.0]).reshape(2, 1, 1)
    half = 0.5 * snr * snr
    base = np.zeros(shape)  # where the push found the hand
    for k in range(n_steps):
        pushed = push is not None and push[0] <= k < push[1]
        if push is not None and k == push[0]:
            base = r.copy()
        y = (base + snr if pushed else r) + noise[k]
        s = s + sign * (snr * (y - r)) - half
        quiet = s <= 0.0
        s = np.where(quiet, 0.0, s)
        onset_sum = np.where(quiet, 0.0, onset_sum + y)
        onset_n = np.where(quiet, 0.0, onset_n + 1.0)
        seg_sum, seg_n = seg_sum + y, seg_n + 1.0
        fired = s > h
        alarm = fired.any(axis=0)
        if alarm.any():
            if pushed:
                detected |= alarm
            else:
                false_alarms += alarm
            # The restart follows the CUSUM that stands higher above its threshold.
            which = np.argmax(np.where(fired, s, -np.inf), axis=0)[None]
            seg_sum = np.where(alarm, np.take_along_axis(onset_sum, which, 0)[0], seg_sum)
            seg_n = np.where(alarm, np.take_along_axis(onset_n, which, 0)[0], seg_n)
            held |= alarm
            s = np.where(alarm, 0.0, s)
            onset_sum = np.where(alarm, 0.0, onset_sum)
            onset_n = np.where(alarm, 0.0, onset_n)
        r = np.where(held, seg_sum / np.maximum(seg_n, 1.0), 0.0)
        square_sum += r * r
        if lo <= k < hi:
            retain_sum += r
    return ObserverRuns(
        detected=detected,
        false_alarms=false_alarms,
        retained=(retain_sum / (hi - lo) - base) / snr,
        drift_rms=np.sqrt(square_sum / n_steps) / snr,
    )


def at_false_alarm_rate(rates: ArrayLike, values: ArrayLike, target: float) -> float:
    """``values`` (H,) read at false-alarm rate ``target`` from a curve measured at ``rates`` (H,),
    interpolated linearly in ``log(rate)``; NaN outside the measured range (no extrapolation)."""
    f = np.asarray(rates, dtype=np.float64)
    v = np.asarray(values, dtype=np.float64)
    if f.shape != v.shape or f.ndim != 1:
        raise ValueError(f"rates, values: expected two 1-D arrays of one length, got {f.shape}, {v.shape}")
    keep = f > 0.0
    if target <= 0.0 or keep.sum() < 2:
        return float("nan")
    f, v = f[keep], v[keep]
    order = np.argsort(f, kind="stable")
    f, v = np.log(f[order]), v[order]
    x = math.log(target)
    if x < f[0] or x > f[-1]:
        return float("nan")
    return float(np.interp(x, f, v))
