"""Consistency of a filter's innovations: windowed chi-square bounds on the NIS, and whiteness.

Under the filter's model the NIS of a step is chi-square with as many degrees of freedom as rows
the step used, and steps are independent, so the NIS summed over a trailing window of ``w`` steps
is chi-square with the window's summed degrees of freedom. :func:`nis_consistency` compares each
window with the two-sided ``1 - alpha`` interval of that distribution: a consistent filter has
about ``alpha`` of its windows outside; windows above the upper bound flag moments the model is
wrong (an object holding the hand, a push). :func:`whiteness` tests the standardised innovations
for autocorrelation (a band of ``+-z/sqrt(n)`` and a Ljung-Box portmanteau statistic).
SciPy's distributions are imported when first needed.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike

from sshc._validate import FloatArray

__all__ = ["NisConsistency", "Whiteness", "chi2_bounds", "nis_consistency", "whiteness"]


def chi2_bounds(dof: ArrayLike, alpha: float = 0.05) -> tuple[FloatArray, FloatArray]:
    """The ``alpha/2`` and ``1 - alpha/2`` quantiles of chi-square with ``dof`` degrees of freedom.

    Zero degrees of freedom give the bounds (0, 0).
    """
    if not 0.0 < alpha < 1.0:
        raise ValueError(f"alpha: must be in (0, 1), got {alpha!r}")
    from scipy.stats import chi2

    d = np.asarray(dof, dtype=np.float64)
    positive = d > 0
    safe = np.where(positive, d, 1.0)
    lower = np.where(positive, chi2.ppf(0.5 * alpha, safe), 0.0)
    upper = np.where(positive, chi2.ppf(1.0 - 0.5 * alpha, safe), 0.0)
    return lower, upper


class NisConsistency(NamedTuple):
    """Windowed NIS of one block, time-major ``(T, ...)``; the first ``window - 1`` steps are NaN.

    The fields:

    window_nis, window_dof : ndarray
        The NIS and degrees of freedom summed over the trailing window.
    lower, upper : ndarray
        The window's chi-square bounds.
    above, below : ndarray of bool
        Windows above the upper and below the lower bound (flags).
    fraction_inside : float
        Of the full windows with at least one degree of freedom, the fraction inside the bounds.
    mean_ratio : float
        Summed NIS over summed degrees of freedom over the whole record (1 when consistent).
    """

    window_nis: FloatArray
    window_dof: FloatArray
    lower: FloatArray
    upper: FloatArray
    above: np.ndarray
    below: np.ndarray
    fraction_inside: float
    mean_ratio: float


def _trailing_sum(values: FloatArray, window: int) -> FloatArray:
    csum = np.cumsum(values, axis=0)
    out = np.full(values.shape, np.nan)
    out[window - 1] = csum[window - 1]
    out[window:] = csum[window:] - csum[:-window]
    return out


def nis_consistency(nis: ArrayLike, dof: ArrayLike, window: int = 25, alpha: float = 0.05) -> NisConsistency:
    """Trailing-window chi-square check of a NIS series ``(T, ...)`` with its degrees of freedom.

    Parameters
    ----------
    nis, dof : array_like, shape (T,) or (T, B)
        Per-step NIS and the degrees of freedom each step used (0 for a step with no rows).
    window : int
        Steps per window (25 steps are 0.5 s at 50 Hz).
    alpha : float
        Two-sided level of the bounds.
    """
    values = np.asarray(nis, dtype=np.float64)
    dofs = np.asarray(dof, dtype=np.float64)
    if values.shape != dofs.shape or values.ndim < 1:
        raise ValueError(f"dof: shape {dofs.shape} differs from the NIS's {values.shape}")
    if isinstance(window, bool) or not isinstance(window, (int, np.integer)) or window < 1:
        raise ValueError(f"window: must be an integer >= 1, got {window!r}")
    if values.shape[0] < window:
        raise ValueError(f"window: {window} steps, but the record has only {values.shape[0]}")
    values = np.where(dofs > 0, values, 0.0)
    w_nis, w_dof = _trailing_sum(values, window), _trailing_sum(dofs, window)
    full = np.isfinite(w_dof) & (w_dof > 0)
    lower, upper = chi2_bounds(np.where(full, w_dof, 0.0), alpha)
    lower, upper = np.where(full, lower, np.nan), np.where(full, upper, np.nan)
    above = full & (w_nis > upper)
    below = full & (w_nis < lower)
    n_full = int(full.sum())
    inside = float(1.0 - (above.sum() + below.sum()) / n_full) if n_full else float("nan")
    total_dof = float(dofs.sum())
    ratio = float(values.sum() / total_dof) if total_dof > 0 else float("nan")
    return NisConsistency(w_nis, w_dof, lower, upper, above, below, inside, ratio)


class Whiteness(NamedTuple):
    """Autocorrelation of standardised innovations, per channel.

    The fields:

    autocorrelation : ndarray, shape (max_lag, C)
        Normalised autocorrelation at lags ``1..max_lag``.
    band : float
        ``z / sqrt(n)``: the two-sided band a white series stays within at each lag.
    fraction_outside : float
        Fraction of (lag, channel) values outside the band (about ``alpha`` when white).
    ljung_box : ndarray, shape (C,)
        ``n (n + 2) sum_k r_k^2 / (n - k)``, chi-square with ``max_lag`` dof when white.
    p_value : ndarray, shape (C,)
        Its chi-square tail probability.
    n : int
        Samples per channel.
    """

    autocorrelation: FloatArray
    band: float
    fraction_outside: float
    ljung_box: FloatArray
    p_value: FloatArray
    n: int


def whiteness(innovations: ArrayLike, max_lag: int = 20, alpha: float = 0.05) -> Whiteness:
    """Whiteness of ``innovations`` ``(T, C)`` (standardised; NaN rows are missing and skipped).

    Each channel's mean is removed; a missing sample contributes to no lag product.
    """
    e = np.asarray(innovations, dtype=np.float64)
    if e.ndim == 1:
        e = e[:, None]
    if e.ndim != 2:
        raise ValueError(f"innovations: expected shape (T, C), got {e.shape}")
    t = e.shape[0]
    if isinstance(max_lag, bool) or not isinstance(max_lag, (int, np.integer)) or not 1 <= max_lag < t:
        raise ValueError(f"max_lag: must be an integer in 1..{t - 1}, got {max_lag!r}")
    from scipy.stats import chi2, norm

    present = np.isfinite(e)
    n = int(present.sum(axis=0).min())
    centred = np.where(present, e - np.nanmean(np.where(present, e, np.nan), axis=0), 0.0)
    var = (centred**2).sum(axis=0) / np.maximum(present.sum(axis=0), 1)
    acf = np.empty((max_lag, e.shape[1]))
    for lag in range(1, max_lag + 1):
        pairs = np.maximum((present[lag:] & present[:-lag]).sum(axis=0), 1)
        acf[lag - 1] = (centred[lag:] * centred[:-lag]).sum(axis=0) / pairs / var
    band = float(norm.ppf(1.0 - 0.5 * alpha) / np.sqrt(n))
    lags = np.arange(1, max_lag + 1)[:, None]
    q = n * (n + 2) * (acf**2 / (n - lags)).sum(axis=0)
    return Whiteness(acf, band, float(np.mean(np.abs(acf) > band)), q, chi2.sf(q, max_lag), n)
