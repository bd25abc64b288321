"""The reduced updates of the structured kernel: the feedback as a direct measurement of p.

For an affine map (:class:`~sshc.estimation.plan.FeedbackReduction`, per covariance group or a
stack of them) and, at the linearisation, for one member of any other map whose Jacobian
determines p (:func:`linearised_single`); see :mod:`sshc.estimation.kernels.structured` for the
equations. Also the kernel's two LAPACK factor helpers. Functions of the plan, the prior and the
measurement; no state.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from scipy.linalg import cho_solve
from scipy.linalg.lapack import dpotrf, dtrtri

from sshc._validate import FloatArray
from sshc.estimation.kernels.base import FeedbackPrecision, Linearisation, Measurement, Posterior, Prior
from sshc.estimation.layout import FilterState
from sshc.estimation.plan import REDUCED_MAX_CONDITION, REDUCED_MAX_VARIANCE, FeedbackReduction, FilterPlan

__all__ = [
    "cholesky_lower",
    "feedback_nis",
    "group_reduction",
    "inverse_lower",
    "linearised_single",
    "reduced_factors",
    "reduced_single",
    "reduced_stack",
    "reduced_z",
]


def cholesky_lower(s: FloatArray) -> FloatArray:
    """Lower Cholesky factor of one ``(n, n)`` matrix (its lower triangle is read)."""
    chol, info = dpotrf(s, lower=1, clean=1)
    if info != 0:
        raise np.linalg.LinAlgError(f"innovation covariance S is not positive definite (dpotrf info={info})")
    return chol


def inverse_lower(chol: FloatArray) -> FloatArray:
    """``L^-1`` of one lower-triangular factor. A triangular inverse and products rather than
    triangular solves with many right-hand sides: OpenBLAS's threaded ``dtrtrs`` is slow at these
    sizes on a busy machine, and the inverse is memoised with the factor."""
    inv, info = dtrtri(chol, lower=1)
    if info != 0:
        raise np.linalg.LinAlgError(f"triangular inverse failed (dtrtri info={info})")
    return inv


def group_reduction(
    plan: FilterPlan, state: FilterState, measurement: Measurement, g: int
) -> FeedbackReduction | None:
    """The :class:`~sshc.estimation.plan.FeedbackReduction` of group ``g``, or None (not affine,
    command rows missing, or the masked feedback does not determine p)."""
    if plan.affine is None:
        return None
    if measurement.window_valid is not None and not measurement.window_valid[g].all():
        return None
    valid = None if measurement.feedback_valid is None else measurement.feedback_valid[g]
    if valid is not None and valid.all():
        valid = None
    scale = None if measurement.r_scale is None else measurement.r_scale[g]
    return plan.reduction(int(state.group_param[g]), valid, scale)


def reduced_z(
    plan: FilterPlan, measurement: Measurement, red: FeedbackReduction, members: Any
) -> tuple[FloatArray, FloatArray]:
    """``z = [y, window]`` (b, n) and the feedback's unexplained residual (b, N)."""
    m = plan.n_controls
    fb = measurement.feedback if members is None else measurement.feedback[members]
    window = measurement.window if members is None else measurement.window[members]
    screened = fb @ red.screen.T
    screened -= red.screen_offset  # the offset and the residual's offset, entry by entry
    return np.concatenate((screened[:, :m], window), axis=1), screened[:, m:]


def reduced_factors(prior_p: FloatArray, red: FeedbackReduction, entry: Any) -> Any:
    """``(red, gain_t, whiten_t, p_post)``: the reduced update's factors for one predicted
    covariance ``prior_p`` (1, n, n), read-only, remembered in the memo's ``entry`` (if any)."""
    m = red.offset.shape[-1]
    s = prior_p[0] + red.r_state
    chol_inv = inverse_lower(cholesky_lower(s))
    y = chol_inv @ red.r_state  # L^-1 R'
    p_post = red.r_state - y.T @ y
    p_post = p_post[None]
    # x+ = z - Y^T L^-1 nu: the map Y^T L^-1 = R' S^-1, transposed for row-wise members.
    gain_t = np.ascontiguousarray((y.T @ chol_inv).T)
    whiten_t = np.ascontiguousarray(chol_inv[:m].T)  # first M rows of L^-1: the feedback NIS
    for value in (p_post, gain_t, whiten_t):
        value.flags.writeable = False
    factors = (red, gain_t, whiten_t, p_post)
    if entry is not None:
        entry[1][id(red)] = factors
    return factors


def _squares(row: list[float]) -> float:
    """The sum of squares of up to four numbers in ``einsum``'s order: two lanes, the even entries
    in one and the odd in the other, added at the end."""
    if len(row) < 3:
        return sum([v * v for v in row], 0.0)
    if len(row) == 3:
        return (row[0] * row[0] + row[2] * row[2]) + row[1] * row[1]
    return (row[0] * row[0] + row[2] * row[2]) + (row[1] * row[1] + row[3] * row[3])


def _einsum_widths() -> frozenset[int]:
    """The widths (up to four) at which :func:`_squares` gives ``einsum``'s bits on this build, on
    a fixed set of rows (the order is the SIMD loop's; a build that adds otherwise keeps einsum)."""
    rows = np.random.default_rng(0).normal(size=(256, 4)) * np.logspace(-6, 6, 256)[:, None]
    widths = set()
    for width in range(5):
        block = rows[:, :width]
        expected = np.einsum("bi,bi->b", block, block).tolist()
        if all(_squares(row) == e for row, e in zip(block.tolist(), expected, strict=True)):
            widths.add(width)
    return frozenset(widths)


_PYTHON_WIDTHS: frozenset[int] | None = None


def feedback_nis(w: FloatArray, residual: FloatArray) -> FloatArray:
    """The reduced update's feedback NIS ``|w|^2 + |residual|^2`` per member, (b,), from the
    whitened position innovations ``w`` (b, M) and the residual (b, N): numpy's ``einsum`` sums.
    One member with rows of at most four entries takes them on Python floats in ``einsum``'s
    order, where this build's ``einsum`` is found to add in it (the same bits, tested)."""
    global _PYTHON_WIDTHS
    if w.shape[0] == 1 and w.shape[1] <= 4 and residual.shape[1] <= 4:
        if _PYTHON_WIDTHS is None:
            _PYTHON_WIDTHS = _einsum_widths()
        if w.shape[1] in _PYTHON_WIDTHS and residual.shape[1] in _PYTHON_WIDTHS:
            return np.array([_squares(w.tolist()[0]) + _squares(residual.tolist()[0])])
    return np.einsum("bi,bi->b", w, w) + np.einsum("bi,bi->b", residual, residual)


def reduced_single(
    plan: FilterPlan, prior: Prior, measurement: Measurement, red: FeedbackReduction
) -> Posterior:
    """The reduced update of one covariance group, its factors from the memo where they are."""
    m = plan.n_controls
    entry = prior.token
    factors = None if entry is None else entry[1].get(id(red))
    if factors is None or factors[0] is not red:
        factors = reduced_factors(prior.P, red, entry)
    _, gain_t, whiten_t, p_post = factors
    if not measurement.nis:  # the common case of a filter without gating: fewest calls
        z = np.empty_like(prior.x)
        np.subtract(measurement.feedback @ red.t_map.T, red.offset, out=z[:, :m])
        z[:, m:] = measurement.window
        nu = z - prior.x
        return Posterior(z - nu @ gain_t, p_post, np.zeros(z.shape[0]))
    z, residual = reduced_z(plan, measurement, red, None)
    nu = z - prior.x
    x_post = z - nu @ gain_t
    return Posterior(x_post, p_post, feedback_nis(nu @ whiten_t, residual))


def reduced_stack(
    plan: FilterPlan,
    state: FilterState,
    prior: Prior,
    measurement: Measurement,
    red: FeedbackReduction,
    groups: Any,
    members: Any,
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """The reduced update of the groups ``groups`` sharing one reduction: means, covariances, NIS."""
    m = plan.n_controls
    s = prior.P[groups] + red.r_state
    chol = np.linalg.cholesky(s)
    y = np.linalg.solve(chol, np.broadcast_to(red.r_state, s.shape))
    p_post = red.r_state - np.swapaxes(y, 1, 2) @ y
    z, residual = reduced_z(plan, measurement, red, members)
    group = state.group if members is None else state.group[members]
    local = np.searchsorted(groups, group)  # each member's row in this stack (groups sorted)
    x_prior = prior.x if members is None else prior.x[members]
    w = np.linalg.solve(chol[local], (z - x_prior)[:, :, None])[:, :, 0]
    x_post = z - np.einsum("bij,bi->bj", y[local], w)
    nis = np.einsum("bi,bi->b", w[:, :m], w[:, :m]) + np.einsum("bi,bi->b", residual, residual)
    return x_post, p_post, nis


def linearised_single(
    plan: FilterPlan,
    state: FilterState,
    prior: Prior,
    measurement: Measurement,
    linearisation: Linearisation,
) -> Posterior | None:
    """The reduced update for one member of a map that is not affine, or None where it does
    not apply (rows missing, noise scaled, ``R_f`` correlated, or ``J`` not determining p).

    Linearised at the prediction, the feedback measures p as the affine case's does: with
    ``U = R_f^-1 J``, ``A = J^T U`` and ``e = p'_f - G``, as ``y = p_prior + A^-1 U^T e`` with
    covariance ``R_y = A^-1``, so the update is the reduced one of size n. Its feedback NIS is
    ``e^T S_f^-1 e`` with ``S_f^-1 = R_f^-1 - U K U^T``, ``K = R_y - R_y S_pp^-1 R_y``, and
    ``S_pp^-1`` read off the leading block of ``L^-1``.
    """
    if (
        measurement.feedback_valid is not None
        or measurement.window_valid is not None
        or measurement.r_scale is not None
        or plan.r_f_diagonal is None
    ):
        return None
    m, n_joints, n = plan.n_controls, plan.n_joints, plan.n_state
    k = int(state.group_param[0])
    variance = plan.r_f_diagonal[k]
    jac = linearisation.jacobian[0]
    u = jac / variance[:, None]  # R_f^-1 J, (N, M)
    info = jac.T @ u
    if m == 1:  # one coordinate: its information is its only eigenvalue
        if not (math.isfinite(info[0, 0]) and info[0, 0] > 0.0):
            return None
        r_y = 1.0 / info
    else:
        info = 0.5 * (info + info.T)
        eig = np.linalg.eigvalsh(info)
        if not (math.isfinite(eig.sum()) and eig[0] > 0.0 and eig[-1] <= REDUCED_MAX_CONDITION * eig[0]):
            return None
        r_y = cho_solve((cholesky_lower(info), True), np.eye(m))
        r_y = 0.5 * (r_y + r_y.T)
    if not np.max(np.abs(r_y)) <= REDUCED_MAX_VARIANCE:
        return None
    e = measurement.feedback[0] - linearisation.value[0]
    score = u.T @ e  # J^T R_f^-1 e
    x_prior = prior.x[0]
    z = np.empty(n)
    z[:m] = x_prior[:m] + r_y @ score
    z[m:] = measurement.window[0]
    r_state = np.zeros((n, n))
    r_state[:m, :m] = r_y
    r_state[m:, m:] = plan.r[k, n_joints:, n_joints:]
    chol_inv = inverse_lower(cholesky_lower(prior.P[0] + r_state))
    y = chol_inv @ r_state  # L^-1 R'
    p_post = r_state - y.T @ y
    x_post = z - y.T @ (chol_inv @ (z - x_prior))
    y_pp = chol_inv[:m, :m] @ r_y
    k_mat = r_y - y_pp.T @ y_pp
    nis = float(e @ (e / variance) - score @ k_mat @ score)
    precision = FeedbackPrecision(None, variance, u, k_mat)
    return Posterior(x_post[None], p_post[None], np.array([nis]), precision)
