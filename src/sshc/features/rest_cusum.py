"""Was the resting hand moved? CUSUMs on the feedback projected onto the synergy manifold.

While the hand rests and its estimate is held (:mod:`sshc.features.rest`), every feedback sample
gives the control-space position ``z_k`` where it puts the hand (:mod:`sshc.features.evidence`),
of covariance ``C = (J^T R_f^-1 J)^-1`` about where the hand is. Against the held reference
``p_ref`` the innovation is the feedback's displacement from the posture the hand holds there,
projected onto the manifold: ``e_k = K (p'_f - clip(G(p_ref)))`` with ``K = C J^T R_f^-1``
(:func:`push_directions`), the clip being the joint limits (a joint held at its limit reads as the
limit, not as a displacement); ``e_k = z_k - p_ref`` wherever ``G(p_ref)`` is inside them. A push
moves the hand along some direction of the manifold; the test weighs the directions a push most
plainly takes, a push of one joint (a finger pushed) each: the displacement that joint ``n`` alone
moved by ``u_n`` leaves on the manifold, ``C J^T R_f^-1 u_n`` (none for a joint the manifold does
not move). A push along another direction is seen by its projections on these.

Each direction is scaled to unit Mahalanobis length (``d^T C^-1 d = 1``), so that its statistic
``t_k = d^T C^-1 e_k`` has unit variance at rest, and for a push of per-sample signal-to-noise
ratio ``size`` along ``d`` the log-likelihood ratio of a sample is ``size t_k - size^2 / 2``
(sign either way). A unit push of joint ``n`` has Mahalanobis length ``l_n = sqrt(a_n^T C a_n)``
on the manifold (:func:`push_geometry`), so a push of ``s`` joint units has ``size = s l_n``,
each direction its own (``size`` may be one number or one per direction). Page's CUSUM of it
(:func:`cusum_step`) is the optimal sequential test for a change of that size along that
direction, the statistic of the Bayes detectors of :mod:`sshc.scenarios.push_bound` and, one size
per joint, :mod:`sshc.scenarios.push_bank`; the test fires when any of the ``2 K`` CUSUMs passes the
threshold. Where it fires, the hand has been displaced since the CUSUM's last zero (its onset):
the estimate restarts at the mean of ``z`` since then, and from there keeps absorbing the samples
that follow (a position held with no process noise: the running mean of the feedback since the
onset), so that what is applied is the push's accumulated displacement, not its first glimpse.

Pure functions, batch-first (``B`` members, ``M`` controls, ``N`` joints, ``K = N`` directions).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from sshc._validate import BoolArray, FloatArray

__all__ = ["CusumTracks", "cusum_start", "cusum_step", "push_directions", "push_geometry"]


def push_geometry(jacobian: FloatArray, r_f: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
    """:func:`push_directions` and each direction's Mahalanobis length per unit joint push.

    Returns the rows (B, N, M) and the gain (B, M, N) of :func:`push_directions`, and ``l_n``,
    shape (B, N): the per-sample signal-to-noise ratio on the manifold of a push of one joint unit
    of joint ``n`` alone (``sqrt(a_n^T C a_n)``, ``a_n = J^T R_f^-1 u_n``; 0 where the row is zero).
    """
    r_inv_j = np.linalg.solve(r_f, jacobian)  # R^-1 J, (B, N, M): row n is (J^T R^-1 u_n)^T
    information = np.einsum("bnm,bnk->bmk", jacobian, r_inv_j)  # C^-1 = J^T R^-1 J
    covariance = np.linalg.pinv(information)
    # Joint n: d = C a_n, so d^T C^-1 = a_n^T and d^T C^-1 d = a_n^T C a_n.
    norm = np.einsum("bnm,bmk,bnk->bn", r_inv_j, covariance, r_inv_j)
    felt = norm > 1e-12 * norm.max(axis=1, keepdims=True)
    scale = np.where(felt, norm, np.inf) ** -0.5
    gain = np.einsum("bmk,bnk->bmn", covariance, r_inv_j)
    length = np.where(felt, np.sqrt(np.where(felt, norm, 0.0)), 0.0)
    return np.asarray(r_inv_j * scale[:, :, None]), np.asarray(gain), np.asarray(length)


def push_directions(jacobian: FloatArray, r_f: FloatArray) -> tuple[FloatArray, FloatArray]:
    """The test's directions and the innovation's gain, from ``jacobian`` (B, N, M) and ``r_f``
    (B, N, N): rows ``d^T C^-1`` of unit Mahalanobis length, one per joint, shape (B, N, M) (a row
    whose direction no joint feels is zero: its CUSUM never rises), and ``K = C J^T R_f^-1``,
    shape (B, M, N), which takes a joint-space residual to its least-squares position change."""
    rows, gain, _ = push_geometry(jacobian, r_f)
    return rows, gain


class CusumTracks(NamedTuple):
    """The CUSUMs of B members, two per direction (the push one way, then the other).

    Attributes
    ----------
    value : ndarray, shape (B, 2K)
        Each CUSUM's log-likelihood ratio (0 at its last zero).
    onset_sum : ndarray, shape (B, 2K, M)
        Sum of the positions ``z`` since each CUSUM's last zero.
    onset_count : ndarray, shape (B, 2K)
    mean_sum : ndarray, shape (B, M)
        After a restart, the sum of ``z`` since the onset it restarted from.
    mean_count : ndarray, shape (B,)
        How many samples ``mean_sum`` holds (0: no restart since the rest began).
    """

    value: FloatArray
    onset_sum: FloatArray
    onset_count: FloatArray
    mean_sum: FloatArray
    mean_count: FloatArray


def cusum_start(size: int, n_directions: int, n_controls: int) -> CusumTracks:
    """B members with every CUSUM at zero and no restart."""
    k = 2 * n_directions
    return CusumTracks(
        np.zeros((size, k)),
        np.zeros((size, k, n_controls)),
        np.zeros((size, k)),
        np.zeros((size, n_controls)),
        np.zeros(size),
    )


def cusum_step(
    tracks: CusumTracks,
    directions: FloatArray,
    innovation: FloatArray,
    z: FloatArray,
    reference: FloatArray,
    size: float | FloatArray,
    threshold: float,
    testing: BoolArray,
) -> tuple[CusumTracks, FloatArray, BoolArray, BoolArray]:
    """One sample of the members ``testing`` (B,): its ``innovation`` (B, M) against ``reference``
    (B, M) and its position ``z`` (B, M); ``size``: the per-sample signal-to-noise ratio of the
    push each CUSUM is tuned to, one number or one per direction (B, K), both signs alike.

    Returns the new tracks, the new reference (B, M), which members fired (B,) and which moved
    their reference (B,: fired, or absorbing samples after an earlier restart). Members not
    testing keep their tracks and reference.
    """
    t = np.einsum("bkm,bm->bk", directions, innovation)
    if np.ndim(size) > 0:
        size = np.concatenate([np.asarray(size), np.asarray(size)], axis=1)
    llr = np.concatenate([t, -t], axis=1) * size - 0.5 * size * size
    value = tracks.value + llr
    quiet = value <= 0.0
    value = np.where(quiet, 0.0, value)
    keep = ~quiet
    onset_sum = np.where(keep[:, :, None], tracks.onset_sum + z[:, None, :], 0.0)
    onset_count = np.where(keep, tracks.onset_count + 1.0, 0.0)
    absorbing = testing & (tracks.mean_count > 0.0)
    mean_sum = np.where(absorbing[:, None], tracks.mean_sum + z, tracks.mean_sum)
    mean_count = np.where(absorbing, tracks.mean_count + 1.0, tracks.mean_count)
    top = value.max(axis=1)
    fired = testing & (top > threshold)
    if fired.any():
        which = np.argmax(value, axis=1)
        rows = np.arange(value.shape[0])
        mean_sum = np.where(fired[:, None], onset_sum[rows, which], mean_sum)
        mean_count = np.where(fired, onset_count[rows, which], mean_count)
        value = np.where(fired[:, None], 0.0, value)
        onset_sum = np.where(fired[:, None, None], 0.0, onset_sum)
        onset_count = np.where(fired[:, None], 0.0, onset_count)
    moved = absorbing | fired
    new_reference = np.where(moved[:, None], mean_sum / np.maximum(mean_count, 1.0)[:, None], reference)
    out = CusumTracks(
        np.where(testing[:, None], value, tracks.value),
        np.where(testing[:, None, None], onset_sum, tracks.onset_sum),
        np.where(testing[:, None], onset_count, tracks.onset_count),
        mean_sum,
        mean_count,
    )
    return out, new_reference, fired, moved
