"""The exact innovation log-likelihood of an affine SSHC model on complete data, batched.

This is what :func:`~sshc.diagnostics.innovations.filter_innovations` with ``commands_once=True``
computes (the filter conditioned on the feedback and on each command once, when it arrives),
for the case a noise fit spends its time on: an affine map, no box projection, every feedback
and command present. Then the measurement rows are the same at every step (the ``N`` feedback
rows and the newest command's ``M`` rows, ``H = [[W, 0], [0, I]]`` on the position and the newest
velocity slot), the covariance recursion does not depend on the data, and it runs once per
parameter set for all sessions, while the means of every set and session advance together:

``P = F P F^T + Q``; ``S = H P H^T + R``; ``e = z - H x - [q0, 0]``; ``x += P H^T S^-1 e``;
Joseph form for ``P``, symmetrised (Eq. 10-16 on those rows). Once ``P`` has settled (no entry
moves more than :data:`SETTLED` of the largest in a step, which is its last bits) its factors
are kept for the rest of the session. The result equals the general filter's to rounding (the
tests compare the two).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from sshc._validate import FloatArray
from sshc.estimation.model import SSHCParams
from sshc.estimation.plan import FilterPlan, filter_plan

__all__ = ["affine_log_likelihood", "supports_affine_likelihood"]

_LOG_2PI = math.log(2.0 * math.pi)
#: The covariance has settled when no entry moves more than this times the largest in a step.
SETTLED = 1e-15
#: Innovations whitened at once: about this many values (32 MB) per chunk of steps.
_CHUNK_VALUES = 1 << 22


def supports_affine_likelihood(plan: FilterPlan, feedback: FloatArray, commands: FloatArray) -> bool:
    """Whether :func:`affine_log_likelihood` applies: an affine map, no box, finite data."""
    return (
        plan.affine is not None
        and plan.box is None
        and bool(np.isfinite(feedback).all())
        and bool(np.isfinite(commands).all())
    )


def affine_log_likelihood(
    params: Sequence[SSHCParams],
    feedback: FloatArray,
    commands: FloatArray,
    start: FloatArray,
    *,
    initial_variance: float = 1e-4,
    sessions: np.ndarray | None = None,
) -> FloatArray:
    """The log-likelihood of S sessions under each of K parameter sets, shape (K, S).

    With ``sessions`` ``(K,)``, set ``k`` is run on session ``sessions[k]`` alone and the result
    is ``(K, 1)`` (each session's own design in one batch).

    Parameters
    ----------
    params : sequence of K SSHCParams
        Sets sharing one affine map and structure (:func:`~sshc.estimation.plan.filter_plan`),
        without the box projection (``constrain_to_box=False``).
    feedback : ndarray, shape (T, S, N)
    commands : ndarray, shape (T, S, M)
        Every entry finite.
    start : ndarray, shape (S, M)
        Each session's starting position (at rest).
    initial_variance : float
        Diagonal of the initial covariance.
    sessions : ndarray of int, shape (K,), optional
        The one session each set runs on (None: every set on every session).
    """
    plan = filter_plan(tuple(params))
    fb = np.asarray(feedback, dtype=np.float64)
    cmd = np.asarray(commands, dtype=np.float64)
    if not supports_affine_likelihood(plan, fb, cmd):
        raise ValueError("affine_log_likelihood: needs an affine map, constrain_to_box=False and finite data")
    assert plan.affine is not None
    origin, weights = plan.affine
    t, n_sessions, n_joints = fb.shape
    m, n, k_sets = plan.n_controls, plan.n_state, plan.size
    rows = n_joints + m
    h = np.zeros((rows, n))
    h[:n_joints, :m] = weights
    h[n_joints:, n - m :] = np.eye(m)
    h_t = np.ascontiguousarray(h.T)
    r = np.zeros((k_sets, rows, rows))
    r[:, :n_joints, :n_joints] = plan.r_f
    r[:, n_joints:, n_joints:] = np.stack([p.r_c for p in plan.params])
    offset = np.concatenate([origin, np.zeros(m)])
    f, f_t, q = plan.transition, plan.transition_t, plan.q
    eye = np.eye(n)
    z = np.concatenate([fb, cmd], axis=2) - offset  # (T, S, rows)
    begin = np.broadcast_to(np.asarray(start, dtype=np.float64), (n_sessions, m))
    index = None
    if sessions is not None:
        index = np.asarray(sessions, dtype=np.intp)
        if index.shape != (k_sets,) or index.min() < 0 or index.max() >= n_sessions:
            raise ValueError(f"sessions: expected {k_sets} indices in 0..{n_sessions - 1}")
        begin = begin[index, None, :]  # set k starts where its own session does
        n_sessions = 1

    x = np.zeros((k_sets, n_sessions, n))
    x[:, :, :m] = begin
    p = np.zeros((k_sets, n, n))
    p[:, np.arange(n), np.arange(n)] = initial_variance
    total = np.zeros((k_sets, n_sessions))
    const = rows * _LOG_2PI
    k = 0
    settled = False
    while k < t and not settled:  # the covariance recursion with the means, until P settles
        x = x @ f_t
        p_prior = f @ p @ f_t + q
        p_prior = 0.5 * (p_prior + p_prior.transpose(0, 2, 1))
        ph_t = p_prior @ h_t  # (K, n, rows)
        chol = np.linalg.cholesky(h @ ph_t + r)
        log_det = 2.0 * np.log(np.diagonal(chol, axis1=1, axis2=2)).sum(axis=1)
        a = np.linalg.solve(chol, ph_t.transpose(0, 2, 1))  # L^-1 H P, (K, rows, n)
        gain_t = np.linalg.solve(chol.transpose(0, 2, 1), a)  # S^-1 H P = (P H^T S^-1)^T
        gain = gain_t.transpose(0, 2, 1)
        i_kh = eye - gain @ h
        new = i_kh @ p_prior @ i_kh.transpose(0, 2, 1) + gain @ r @ gain_t
        new = 0.5 * (new + new.transpose(0, 2, 1))
        scale = np.abs(p).max(axis=(1, 2))[:, None, None]
        settled = bool(np.all(np.abs(new - p) <= SETTLED * scale))
        p = new
        z_k = z[k] if index is None else z[k][index][:, None, :]
        e = z_k - x @ h_t  # (K, S, rows), S = 1 with ``sessions``
        w = np.linalg.solve(chol, e.transpose(0, 2, 1))  # L^-1 e, (K, rows, S)
        total -= 0.5 * (np.einsum("kis,kis->ks", w, w) + log_det[:, None] + const)
        x = x + e @ gain_t
        k += 1
    # P has settled: the same gain and S from here on; the means advance step by step and their
    # innovations are whitened a chunk at a time.
    chunk_steps = max(1, min(512, _CHUNK_VALUES // (k_sets * n_sessions * rows)))
    while k < t:
        stop = min(t, k + chunk_steps)
        chunk = z[k:stop] if index is None else z[k:stop][:, index, None, :]  # (c, K|., S, rows)
        innovations = np.empty((stop - k, k_sets, n_sessions, rows))
        for j in range(stop - k):
            x = x @ f_t
            e = chunk[j] - x @ h_t
            innovations[j] = e
            x = x + e @ gain_t
        stacked = innovations.transpose(1, 3, 0, 2).reshape(k_sets, rows, -1)  # (K, rows, c S)
        w = np.linalg.solve(chol, stacked).reshape(k_sets, rows, stop - k, n_sessions)
        total -= 0.5 * (np.einsum("kics,kics->ks", w, w) + (stop - k) * (log_det[:, None] + const))
        k = stop
    return total
