"""Measurement updates on a subset of the rows, and a Cholesky factorisation that does not give up.

Part of the robust SSHC (:mod:`sshc.estimation.robust`, which documents the policy).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from scipy.linalg import cho_factor, cho_solve

from sshc._validate import BoolArray, FloatArray
from sshc.estimation.ekf import GaussianState

__all__ = ["MaskedUpdate", "factor_with_jitter", "masked_condition_on"]


def factor_with_jitter(
    s: FloatArray, levels: tuple[float, ...]
) -> tuple[tuple[FloatArray, bool] | None, float]:
    """Cholesky factor of ``S`` ``(m, m)``, loading the diagonal if needed.

    Returns ``(factor, jitter)``: ``jitter`` is 0 when ``S`` factorised as it is, the relative
    load used otherwise; ``(None, nan)`` if no level of ``levels`` helped.
    """
    diag = np.abs(np.diag(s))
    scale = float(diag.mean()) if diag.size and np.all(np.isfinite(diag)) else float("nan")
    for level in (0.0, *levels):
        if level and not (np.isfinite(scale) and scale > 0.0):
            break
        loaded = s if level == 0.0 else s + np.eye(s.shape[0]) * (level * scale)
        try:
            factor = cho_factor(loaded, lower=True, check_finite=False)
        except np.linalg.LinAlgError:
            continue
        if np.all(np.isfinite(factor[0])):
            return factor, level
    return None, float("nan")


class MaskedUpdate(NamedTuple):
    """Result of :func:`masked_condition_on`.

    ``jitter``: see :func:`factor_with_jitter`; ``skipped``: no update was possible and ``P`` was
    inflated; ``repaired``: ``P`` was not finite and was replaced by the fallback.
    """

    posterior: GaussianState
    jitter: float
    skipped: bool
    repaired: bool


def masked_condition_on(
    prior: GaussianState,
    innovation: FloatArray,
    big_h: FloatArray,
    r: FloatArray,
    valid: BoolArray,
    *,
    r_scale: FloatArray | None = None,
    jitter: tuple[float, ...] = (1e-10, 1e-8, 1e-6),
    inflation: float = 0.05,
    fallback: FloatArray | None = None,
) -> MaskedUpdate:
    """Eq. 13-16 (Cholesky gain, Joseph form) on the rows of ``valid`` only.

    The rows of ``H``, ``R`` and the innovation outside ``valid`` are dropped; with no row left
    the prior is returned unchanged. With every row valid this is
    :func:`~sshc.estimation.ekf.condition_on`.

    Parameters
    ----------
    prior : GaussianState
        ``x`` ``(n,)``, ``P`` ``(n, n)``.
    innovation : ndarray, shape (m,)
        ``z - h(x)``; entries outside ``valid`` are not read (may be NaN).
    big_h : ndarray, shape (m, n)
    r : ndarray, shape (m, m)
        Measurement covariance of all rows.
    valid : ndarray of bool, shape (m,)
    r_scale : ndarray of shape (m,), optional
        Per-row standard-deviation factors: ``R`` becomes ``D R D`` with ``D = diag(r_scale)``.
    jitter : tuple of float
        Relative diagonal loads for :func:`factor_with_jitter`.
    inflation : float
        On a skipped update ``P`` becomes ``(1 + inflation) P``.
    fallback : ndarray of shape (n, n), optional
        Covariance used if ``P`` is not finite (default ``I``).
    """
    rows = np.flatnonzero(valid)
    if rows.size == 0:
        return MaskedUpdate(prior, 0.0, False, False)
    h_v = big_h[rows]
    r_v = r[np.ix_(rows, rows)]
    if r_scale is not None:
        d = r_scale[rows]
        r_v = r_v * d[:, None] * d[None, :]
    ph_t = prior.P @ h_v.T
    s = h_v @ ph_t + r_v  # Eq. 13 on the valid rows
    factor, used = factor_with_jitter(s, jitter)
    if factor is not None:
        gain = cho_solve(factor, ph_t.T, check_finite=False).T  # Eq. 14
        x = prior.x + gain @ innovation[rows]  # Eq. 15
        i_kh = np.eye(prior.x.shape[0]) - gain @ h_v
        p = i_kh @ prior.P @ i_kh.T + gain @ r_v @ gain.T  # Eq. 16, Joseph form
        p = 0.5 * (p + p.T)
        if np.all(np.isfinite(x)) and np.all(np.isfinite(p)):
            return MaskedUpdate(GaussianState(x, p), used, False, False)
    p = prior.P
    if not np.all(np.isfinite(p)):
        p_new = np.eye(p.shape[0]) if fallback is None else np.array(fallback, dtype=np.float64)
        return MaskedUpdate(GaussianState(prior.x, p_new), used, True, True)
    return MaskedUpdate(GaussianState(prior.x, (1.0 + inflation) * 0.5 * (p + p.T)), used, True, False)
