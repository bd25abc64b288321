"""The batched SSHC step for members that share covariances (:mod:`sshc.estimation.batched_groups`).

With a constant Jacobian ``H = blockdiag(W, I)`` and fixed ``Q`` the whole step is affine in the
previous mean once the group's gain ``K`` is known. Per group (G of them, each with one covariance):

* the covariance update of :mod:`sshc.estimation.fast`: ``P = F P F^T + Q``, ``S = H P H^T + R =
  L L^T``, ``W = L^{-1} H P``, ``P+ = P - W^T W``, and the gain ``K^T = L^{-T} W = S^{-1} H P``;
* the mean map ``x+ = F x + K (z - H F x - c) = A x + K (z - c)`` with ``A = (I - K H) F`` and
  ``c = [q0, 0]`` (the map's offset), so that ``x+^T = x^T A^T + (z - c)^T K^T`` for all of the
  group's members in two matrix products.

Then, per member, the projection onto the control box and Eq. 18-19 (two more small products). The
per-member arithmetic runs on member-last arrays ``(dim, B)``, whose rows are contiguous; the
returned means, command windows and joint commands are batch-leading views of them.
This is algebraically :func:`sshc.estimation.ekf.sshc_step` on each member; the results agree to
rounding (the tests hold them to 1e-12 against the dense and the structure-aware single steps).
Per member that is about a dozen whole-batch numpy operations on ``(B, n)`` arrays and nothing that
grows with the covariance, so a batch of many trials of one controller costs little more than one.
"""

from __future__ import annotations

import weakref
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np
from scipy.linalg.lapack import dpotrf, dtrtri

from sshc._validate import FloatArray
from sshc.estimation.batched_groups import CovarianceGroups
from sshc.estimation.batched_members import TriangularSolve, solve_lower
from sshc.synergy.linear import LinearSynergy

if TYPE_CHECKING:  # pragma: no cover - import cycle at run time
    from sshc.estimation.batched import BatchedParams

__all__ = ["SharedPlan", "shared_plan", "shared_step"]


#: How many recent steps' gains :class:`GainMemo` keeps.
GAIN_MEMO_SIZE = 16

_GainEntry = tuple["CovarianceGroups", bytes, tuple[FloatArray, FloatArray]]


class GainMemo:
    """The gains of the last few steps, for a step whose covariances are bit for bit one of theirs.

    Entries ``(groups, P's bytes, (P+, mean map))`` (see :func:`_group_gains`), newest first, at
    most :data:`GAIN_MEMO_SIZE`; the tuple of entries is replaced whole by one attribute assignment.
    The gains depend on the previous covariances and the groups' noise only, and with fixed noise
    the covariance recursion settles, in floating point, on a fixed point or a short cycle of
    rounding (4-12 steps at the paper's size), from where every step would compute one of a few
    gains again. A hit returns them (``P+`` copied, the map read-only), so it changes no result.
    """

    __slots__ = ("recent",)

    def __init__(self) -> None:
        self.recent: tuple[_GainEntry, ...] = ()


@dataclass(frozen=True, eq=False)
class SharedPlan:
    """Constants of the shared-covariance step of one :class:`~sshc.estimation.batched.BatchedParams`.

    Attributes
    ----------
    f, f_t : ndarray, shape (n, n)
        ``F`` and ``F^T``.
    h, h_t : ndarray, shapes (m, n) and (n, m)
        ``H = blockdiag(W, I)`` and ``H^T``.
    hf_t : ndarray, shape (n, m)
        ``(H F)^T``.
    output_t : ndarray, shape (n, M)
        Eq. 19 as a matrix, transposed: ``position = x @ output_t``.
    origin, weights_t : ndarray, shapes (N,) and (M, N)
        ``q0`` and ``W^T`` of the linear map.
    output, weights : ndarray, shapes (M, n) and (N, M)
        The same two matrices untransposed (for the member-last layout).
    box_column, joints_column : tuple of two ndarrays of shapes (M, 1) and (N, 1), or None
        Control box and joint limits as columns, when the params clip to them.
    gains_memo : GainMemo
        The last few steps' gains (the one mutable member; it never changes a result).
    """

    f: FloatArray
    f_t: FloatArray
    h: FloatArray
    h_t: FloatArray
    hf_t: FloatArray
    output_t: FloatArray
    origin: FloatArray
    weights_t: FloatArray
    output: FloatArray
    weights: FloatArray
    box_column: tuple[FloatArray, FloatArray] | None
    joints_column: tuple[FloatArray, FloatArray] | None
    gains_memo: GainMemo = field(default_factory=GainMemo, repr=False)


def _build(bparams: BatchedParams) -> SharedPlan:
    g = bparams.synergy
    if not isinstance(g, LinearSynergy):
        raise ValueError("shared covariances need a LinearSynergy")
    first = bparams.members[0]
    m, n, n_joints, dt = bparams.n_controls, bparams.n_state, bparams.n_joints, bparams.dt
    big_h = np.zeros((bparams.n_measurement, n))
    big_h[:n_joints, :m] = g.weights
    big_h[n_joints:, m:] = np.eye(n - m)
    output = np.tile(dt * np.eye(m), (1, 1 + bparams.n_slots))
    output[:, :m] = np.eye(m)
    box, limits = g.control_box, g.joint_limits
    arrays: dict[str, Any] = {
        "f": np.array(first.F),
        "f_t": np.ascontiguousarray(first.F.T),
        "h": big_h,
        "h_t": np.ascontiguousarray(big_h.T),
        "hf_t": np.ascontiguousarray((big_h @ first.F).T),
        "output_t": np.ascontiguousarray(output.T),
        "origin": np.array(g.origin),
        "weights_t": np.ascontiguousarray(g.weights.T),
    }
    for value in arrays.values():
        value.flags.writeable = False
    box_column = (box.lower[:, None].copy(), box.upper[:, None].copy()) if first.constrain_to_box else None
    joints_column = (
        (limits.lower[:, None].copy(), limits.upper[:, None].copy()) if first.clip_output else None
    )
    return SharedPlan(
        **arrays,
        output=np.ascontiguousarray(output),
        weights=np.array(g.weights),
        box_column=box_column,
        joints_column=joints_column,
    )


_PLANS: dict[int, tuple[weakref.ref[BatchedParams], SharedPlan]] = {}


def shared_plan(bparams: BatchedParams) -> SharedPlan:
    """The :class:`SharedPlan` of ``bparams``, computed on first use and memoised per object."""
    key = id(bparams)
    entry = _PLANS.get(key)
    if entry is not None and entry[0]() is bparams:
        return entry[1]
    plan = _build(bparams)

    def forget(_ref: weakref.ref[BatchedParams], key: int = key) -> None:
        _PLANS.pop(key, None)

    _PLANS[key] = (weakref.ref(bparams, forget), plan)
    return plan


def _clip(a: FloatArray, bounds: tuple[FloatArray, FloatArray] | None) -> FloatArray:
    """``a`` clipped into ``bounds`` in place (maximum then minimum, as ``np.clip``)."""
    if bounds is not None:
        np.minimum(np.maximum(a, bounds[0], out=a), bounds[1], out=a)
    return a


# groups -> (the params they were built for, dense Q (G, n, n), dense R (G, m, m)), weakly.
_NOISE: weakref.WeakKeyDictionary[CovarianceGroups, tuple[weakref.ReferenceType[Any], FloatArray, FloatArray]]
_NOISE = weakref.WeakKeyDictionary()


def _dense_noise(bparams: BatchedParams, groups: CovarianceGroups) -> tuple[FloatArray, FloatArray]:
    """Each group's ``Q`` and ``R`` as dense matrices, built from its blocks once."""
    entry = _NOISE.get(groups)
    if entry is not None and entry[0]() is bparams:
        return entry[1], entry[2]
    k, n, n_meas = groups.size, bparams.n_state, bparams.n_measurement
    q_flat, r_flat = np.zeros((k, n * n)), np.zeros((k, n_meas * n_meas))
    q_flat[:, bparams.q_index] = groups.q_value
    r_flat[:, bparams.r_index] = groups.r_value
    q, r = q_flat.reshape(k, n, n), r_flat.reshape(k, n_meas, n_meas)
    q.flags.writeable = False
    r.flags.writeable = False
    _NOISE[groups] = (weakref.ref(bparams), q, r)
    return q, r


def _group_gains(
    bparams: BatchedParams,
    plan: SharedPlan,
    groups: CovarianceGroups,
    p_prev: FloatArray,
    method: TriangularSolve,
) -> tuple[FloatArray, FloatArray]:
    """Each group's posterior covariance ``(G, n, n)`` and mean map ``(G, n, n + m + 1)``.

    ``x+ = [A | K | -K_f q0] [x ; z ; 1]`` with ``A = (I - K H) F`` and ``K = [K_f, K_c]``. From the
    plan's :class:`GainMemo` when ``p_prev`` and ``groups`` are those of a recent step; the covariance is
    always a new array, the maps are read-only.
    """
    key, memo = p_prev.tobytes(), plan.gains_memo
    recent = memo.recent
    for entry in recent:
        if entry[1] == key and entry[0] is groups:
            cov, maps = entry[2]
            return cov.copy(), maps
    cov, gain_t, a_t = _compute_gains(bparams, plan, groups, p_prev, method)
    n_joints = bparams.n_joints
    maps = np.concatenate(
        (
            np.swapaxes(a_t, 1, 2),
            np.swapaxes(gain_t, 1, 2),
            -(plan.origin @ gain_t[:, :n_joints])[:, :, None],
        ),
        axis=2,
    )
    cov.flags.writeable = False
    maps.flags.writeable = False
    memo.recent = ((groups, key, (cov, maps)), *recent[: GAIN_MEMO_SIZE - 1])
    return cov.copy(), maps


def _compute_gains(
    bparams: BatchedParams,
    plan: SharedPlan,
    groups: CovarianceGroups,
    p_prev: FloatArray,
    method: TriangularSolve,
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """:func:`_group_gains` without the memo."""
    k = p_prev.shape[0]
    # F P F^T + Q and S = H P H^T + R with the dense F, H, Q and R: a few tiny products (the zeros
    # of F and H add exactly) and additions.
    q, r = _dense_noise(bparams, groups)
    p = plan.f @ p_prev @ plan.f_t
    p += q
    hp_t = p @ plan.h_t  # P H^T
    s = plan.h @ hp_t
    s += r
    if k == 1:
        # One group: LAPACK on the 2-D arrays is cheaper than numpy's stacked calls. s.T is
        # F-contiguous, so dpotrf factors s's lower triangle as S = U^T U in place; then the small
        # triangular inverse U^{-1} (dtrtri; OpenBLAS's multi-threaded dtrtrs is pathologically slow at
        # this size on a busy machine) and two products give W = U^{-T} H P and K^T = U^{-1} W.
        u, info = dpotrf(s[0].T, lower=0, clean=1, overwrite_a=1)
        if info != 0:
            raise np.linalg.LinAlgError(
                f"innovation covariance S is not positive definite (dpotrf info={info})"
            )
        u_inv, info = dtrtri(u, lower=0)
        if info != 0:
            raise np.linalg.LinAlgError(f"triangular inverse failed (dtrtri info={info})")
        w0 = u_inv.T @ hp_t[0].T
        w, gain_t = w0[None], (u_inv @ w0)[None]
    else:
        chol = np.linalg.cholesky(s)
        w = solve_lower(chol, np.swapaxes(hp_t, 1, 2), method)  # (G, m, n): W = L^{-1} H P
        gain_t = np.linalg.solve(np.swapaxes(chol, 1, 2), w)  # K^T = L^{-T} W
    post = np.swapaxes(w, 1, 2) @ w
    np.subtract(p, post, out=post)
    cov = post + np.swapaxes(post, 1, 2)
    cov *= 0.5
    return cov, gain_t, plan.f_t - plan.hf_t @ gain_t  # A^T = ((I - K H) F)^T


def shared_step(
    bparams: BatchedParams,
    groups: CovarianceGroups,
    x_prev: FloatArray,
    p_prev: FloatArray,
    old_commands: FloatArray,
    feedback: FloatArray,
    command: FloatArray,
    method: TriangularSolve = "auto",
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """One step of B members whose covariances ``p_prev`` ``(G, n, n)`` are shared per ``groups``.

    Returns the new means ``(B, n)``, group covariances ``(G, n, n)``, command windows ``(B, L, M)``
    and the joint commands ``(B, N)`` (all new arrays).
    """
    plan = shared_plan(bparams)
    b, n_joints, n = bparams.size, bparams.n_joints, bparams.n_state

    cov, maps = _group_gains(bparams, plan, groups, p_prev, method)
    k = cov.shape[0]

    # Per member, in a member-last layout (every array below is (dim, B) in memory, so its rows are
    # contiguous): x+ = A x + K_f p'_f + K_c v_c - K_f q0, with K = [K_f, K_c], for each group, as
    # one product [A | K_f | K_c | -K_f q0] [x ; p'_f ; new window ; 1] per group.
    m, n_slots = bparams.n_controls, bparams.n_slots
    width = n_slots * m
    inputs = np.empty((n + n_joints + width + 1, b))
    inputs[:n] = x_prev.T
    inputs[n : n + n_joints] = feedback.T
    window = inputs[n + n_joints : n + n_joints + width]  # the new command window, slot-major rows
    window[:-m] = old_commands.reshape(b, width)[:, m:].T
    window[-m:] = command.T
    inputs[-1] = 1.0
    if k == 1:
        x = maps[0] @ inputs
    else:
        x = np.empty((n, b))
        for i, rows in enumerate(groups.members):
            x[:, rows] = maps[i] @ inputs[:, rows]
    _clip(x[:m], plan.box_column)  # the position onto the control box (the velocities are unbounded)
    position = _clip(plan.output @ x, plan.box_column)  # Eq. 19
    q = plan.weights @ position
    q += plan.origin[:, None]
    _clip(q, plan.joints_column)  # Eq. 18
    # Back to the batch-leading shapes, as views of the member-last arrays.
    return x.T, cov, window.reshape(n_slots, m, b).transpose(2, 0, 1), q.T
