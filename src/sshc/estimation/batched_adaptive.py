"""Adaptive process noise (:mod:`sshc.estimation.adaptive`) for a batch of SSHCs.

The same quantities as :func:`~sshc.estimation.adaptive.noise_scale` and
:func:`~sshc.estimation.adaptive.next_monitor`, for B members at once: the monitor ``a`` is
``(B, M)``, the Jacobians ``(N, M)`` (shared) or ``(B, N, M)``, the feedback innovations ``(B, N)``.
The members share the :class:`~sshc.estimation.adaptive.AdaptiveProcessNoise` settings and may differ
in ``R_f`` and ``Q_p``. With adaptive noise the covariance depends on the data, so every member has
its own (see :mod:`sshc.estimation.batched_groups`).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy.linalg import cho_solve

from sshc._validate import FloatArray
from sshc.estimation.adaptive import AdaptiveProcessNoise, manifold_step_from_information
from sshc.estimation.model import SSHCParams

__all__ = ["AdaptivePlan", "adaptive_plan", "batched_next_monitor", "batched_noise_scale"]


@dataclass(frozen=True, eq=False)
class AdaptivePlan:
    """Per-member constants of the adaptive noise.

    Attributes
    ----------
    settings : AdaptiveProcessNoise
        Shared by every member.
    beta : float
        Weight of the newest sample of the moving average.
    threshold : float
        Chi-square quantile with M degrees of freedom.
    r_f_inv : ndarray, shape (B, N, N)
        ``R_f^{-1}`` of each member.
    q_p : ndarray, shape (B, M, M)
        ``Q_p`` of each member (scaled by ``s_k - 1`` and added to the predicted covariance).
    shared_r_f : bool
        True if every member has the same ``R_f`` (then, with a constant Jacobian, the information
        matrix is computed once for the batch).
    """

    settings: AdaptiveProcessNoise
    beta: float
    threshold: float
    r_f_inv: FloatArray
    q_p: FloatArray
    shared_r_f: bool = False


def adaptive_plan(members: Sequence[SSHCParams]) -> AdaptivePlan | None:
    """The :class:`AdaptivePlan` of ``members``, or None if they have no adaptive noise.

    Raises
    ------
    ValueError
        If some members have adaptive noise and others do not, or their settings differ.
    """
    settings = members[0].adaptive
    for i, member in enumerate(members[1:], start=1):
        if member.adaptive != settings:
            raise ValueError(
                f"members[{i}]: adaptive={member.adaptive!r} differs from members[0].adaptive={settings!r}"
            )
    if settings is None:
        return None
    first = members[0]
    eye = np.eye(first.n_joints)
    r_f_inv = np.stack([cho_solve(p.r_f_cho, eye, check_finite=False) for p in members])
    q_p = np.stack([np.asarray(p.q_p, dtype=np.float64) for p in members])
    for value in (r_f_inv, q_p):
        value.flags.writeable = False
    shared = all(np.array_equal(p.r_f, first.r_f) for p in members[1:])
    return AdaptivePlan(
        settings, settings.beta(float(first.dt)), settings.threshold(first.n_controls), r_f_inv, q_p, shared
    )


def _information(plan: AdaptivePlan, jac: FloatArray) -> tuple[FloatArray, FloatArray]:
    """``R_f^{-1} J`` and ``J^T R_f^{-1} J``: ``(N, M)`` and ``(M, M)`` when every member has the same
    ``R_f`` and ``J`` is shared, else ``(B, N, M)`` and ``(B, M, M)``."""
    r_f_inv = plan.r_f_inv[0] if plan.shared_r_f and jac.ndim == 2 else plan.r_f_inv
    r_inv_j = r_f_inv @ jac
    return r_inv_j, np.swapaxes(jac, -1, -2) @ r_inv_j


def batched_noise_scale(plan: AdaptivePlan, monitor: FloatArray, jac: FloatArray) -> FloatArray:
    """``s_k`` ``(B,)``, each member's factor on ``Q_p`` for the next prediction."""
    settings, beta = plan.settings, plan.beta
    _, info = _information(plan, jac)
    if info.ndim == 2:
        quadratic = np.einsum("bi,ij,bj->b", monitor, info, monitor)
    else:
        quadratic = np.einsum("bi,bij,bj->b", monitor, info, monitor)
    d2 = (2.0 - beta) / beta * quadratic
    excess = d2 / plan.threshold - 1.0
    return np.minimum(settings.max_scale, 1.0 + settings.gain * np.maximum(0.0, excess))


def batched_next_monitor(
    plan: AdaptivePlan, monitor: FloatArray, jac: FloatArray, feedback_innovation: FloatArray
) -> FloatArray:
    """The moving averages ``a_k`` ``(B, M)`` after this step's feedback innovations ``(B, N)``."""
    r_inv_j, info = _information(plan, jac)
    if r_inv_j.ndim == 2:
        rhs = feedback_innovation @ r_inv_j
    else:
        rhs = np.einsum("bnm,bn->bm", r_inv_j, feedback_innovation)
    try:
        if info.ndim == 2:
            step = np.linalg.solve(info, rhs.T).T  # (J^T R^-1 J)^-1 J^T R^-1 e, all members at once
        else:
            step = np.linalg.solve(info, rhs[:, :, None])[:, :, 0]
    except np.linalg.LinAlgError:
        # Some member's J has lost rank (joints at their limits): as manifold_step, the
        # minimum-norm least-squares step, member by member.
        info_b = np.broadcast_to(info, (rhs.shape[0], *info.shape[-2:]))
        step = np.stack([manifold_step_from_information(i, r) for i, r in zip(info_b, rhs, strict=True)])
    return (1.0 - plan.beta) * monitor + plan.beta * step
