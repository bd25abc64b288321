"""Where the joint feedback puts the hand on the synergy manifold, for B members at once.

The weighted least-squares step from an estimate ``p``: with ``J = dG/dp`` at ``p``,
``e = p'_f - G(p)`` and the feedback covariance ``R_f``,

    z = p + (J^T R_f^-1 J)^+ J^T R_f^-1 e,      cov(z) = (J^T R_f^-1 J)^+.

The pseudo-inverse leaves out a coordinate that no joint feels (a joint-limited map whose joints
sit at their limits has zero Jacobian rows). Both restart tests of :mod:`sshc.estimation.restarts`
weigh their evidence with it.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from sshc._validate import FloatArray

__all__ = ["FeedbackPositions", "feedback_positions"]


class FeedbackPositions(NamedTuple):
    """``z`` (B, M), ``J^T R_f^-1 J`` (B, M, M) and its pseudo-inverse (B, M, M)."""

    positions: FloatArray
    information: FloatArray
    covariance: FloatArray


def feedback_positions(
    p: FloatArray, jacobian: FloatArray, residual: FloatArray, r_f: FloatArray
) -> FeedbackPositions:
    """The positions the feedback gives, from ``p`` (B, M), ``jacobian`` (B, N, M), the residual
    ``p'_f - G(p)`` (B, N) and ``r_f`` (B, N, N)."""
    r_inv_j = np.linalg.solve(r_f, jacobian)  # R_f^-1 J, (B, N, M)
    information = np.einsum("bnm,bnk->bmk", jacobian, r_inv_j)
    try:
        covariance = np.linalg.inv(information)
    except np.linalg.LinAlgError:  # some member has a coordinate that no joint feels
        covariance = np.linalg.pinv(information)
    step = np.einsum("bmk,bk->bm", covariance, np.einsum("bnm,bn->bm", r_inv_j, residual))
    return FeedbackPositions(p + step, information, covariance)
