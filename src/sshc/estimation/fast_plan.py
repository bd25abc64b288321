"""The plan of the structure-aware SSHC step: what :mod:`sshc.estimation.fast` derives once per params.

:func:`fast_plan` memoises a :class:`FastPlan` per :class:`~sshc.estimation.model.SSHCParams`
object (weakly referenced, so the cache never keeps parameters alive): the index arrays of the
block-diagonal noise and of the transition, the dense blocks, the output map (Eq. 19) and, when
the feedback determines p (:func:`feedback_as_position`), the constants of the reduced update. All
of it is read-only, except :class:`FactorMemo`, a memo that never changes a result. The algebra
these constants serve is documented in :mod:`sshc.estimation.fast`.
"""

from __future__ import annotations

import weakref
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.linalg import cho_factor, cho_solve

from sshc._validate import FloatArray
from sshc.estimation.model import SSHCParams
from sshc.synergy.linear import LinearSynergy

__all__ = [
    "DENSE_TRANSITION_MAX",
    "FACTOR_MEMO_SIZE",
    "REDUCED_MAX_CONDITION",
    "REDUCED_MAX_VARIANCE",
    "SMALL_STATE_MAX",
    "SPLIT_SOLVE_MIN",
    "FactorMemo",
    "FastPlan",
    "IndexArray",
    "block_diagonal_flat_indices",
    "block_diagonal_values",
    "fast_plan",
    "feedback_as_position",
    "transition_source",
]

IndexArray = NDArray[np.intp]

#: Largest state size n whose prediction multiplies by a dense ``F`` (above it: block gathers).
DENSE_TRANSITION_MAX = 64
#: Largest state size n whose reduced update is :func:`_small_reduced_step` (see there).
SMALL_STATE_MAX = 30
#: Smallest state size n whose reduced update splits its triangular solve in two (see _split_solve).
SPLIT_SOLVE_MIN = 80
#: Largest condition number of ``W^T R_f^{-1} W`` for which the reduced (``H = I``) update is used.
REDUCED_MAX_CONDITION = 1e8
#: How many recent steps' factors of ``S`` a plan's :class:`FactorMemo` keeps.
FACTOR_MEMO_SIZE = 4
#: Largest entry of ``R_y`` for which the reduced update is used (its rounding error is eps times it).
REDUCED_MAX_VARIANCE = 1e4


def block_diagonal_flat_indices(first: int, block: int, n_blocks: int) -> IndexArray:
    """Flat (C-order) indices of ``blockdiag(A, B, ..., B)`` inside a square matrix.

    ``A`` is ``first x first`` and there are ``n_blocks`` copies of the ``block x block`` matrix
    ``B``. The indices are in the order ``A.ravel()`` then each ``B.ravel()``, so that
    ``flat[idx] += values`` adds the blocks of a block-diagonal matrix without touching zeros.
    """
    size = first + block * n_blocks
    rows_a, cols_a = np.divmod(np.arange(first * first), first)
    head = rows_a * size + cols_a
    rows_b, cols_b = np.divmod(np.arange(block * block), block)
    starts = first + block * np.arange(n_blocks)
    tail = (starts[:, None] + rows_b[None, :]) * size + (starts[:, None] + cols_b[None, :])
    return np.concatenate([head, tail.ravel()]).astype(np.intp)


def block_diagonal_values(first: FloatArray, block: FloatArray, n_blocks: int) -> FloatArray:
    """Entries for :func:`block_diagonal_flat_indices`: ``first.ravel()``, then ``block.ravel()`` n times."""
    return np.concatenate([first.ravel(), np.tile(block.ravel(), n_blocks)])


def transition_source(n_controls: int, n_slots: int, shift: bool) -> IndexArray:
    """For each state coordinate, the coordinate of the previous state that ``F`` copies into it.

    ``F = S + E`` with ``S`` the selection ``(S x)[i] = x[src[i]]`` and ``E`` the integrator term
    ``dt v[k-d_f]`` in the p rows. Shape ``(M (1 + L),)``.
    """
    blocks = np.arange(1 + n_slots)
    if shift:
        # Slot j takes slot j + 1; the newest slot (last block) is the random walk and keeps itself.
        blocks[1:-1] += 1
    return (blocks[:, None] * n_controls + np.arange(n_controls)[None, :]).ravel().astype(np.intp)


class FactorMemo:
    """The Cholesky factors of the innovation covariance ``S`` for the last few prior covariances.

    In the reduced update ``S = F P F^T + Q + R'``, its factor and ``P+`` depend on the previous
    posterior covariance ``P`` and the plan's constants only. With a linear map and fixed noise the
    covariance recursion does not depend on the data, and in floating point it settles on a fixed
    point or a short cycle of rounding (2-4 steps): from then on every step factors one of a few
    ``S`` again. The memo keeps ``(P's bytes, factor, P+ or None)`` of the last
    :data:`FACTOR_MEMO_SIZE` steps that computed a factor, newest first; a step whose ``P`` is bit
    for bit one of theirs reuses the factor (and, from the second reuse on, ``P+``, stored at the
    first) instead of forming and factoring ``S`` again. Reuse gives exactly the same
    floating-point result (the same numbers go into the same calls), so it is invisible except in
    speed. The entries are one tuple, replaced whole (a single attribute assignment), so
    concurrent steps on one plan can only miss the memo, never see half of an entry.
    """

    __slots__ = ("recent",)

    def __init__(self) -> None:
        self.recent: tuple[tuple[bytes, FloatArray, FloatArray | None], ...] = ()


@dataclass(frozen=True)
class FastPlan:
    """Index arrays, constants and dense blocks of one :class:`SSHCParams`, derived once.

    Attributes
    ----------
    n_controls, n_joints, n_slots, n_state, n_meas : int
        ``M``, ``N``, ``L``, ``n = M (1 + L)``, ``m = N + M L``.
    dt : float
        Sample interval.
    shift : bool
        True for the ``"shift"`` transition.
    source : ndarray of intp, shape (n,)
        See :func:`transition_source`.
    source_2d : ndarray of intp, shape (n, n)
        Flat indices into ``(n, n)`` with ``P.take(source_2d) = P[source][:, source]``.
    q_index, q_value : ndarray, shape (M^2 (1 + L),)
        Flat indices into ``(n, n)`` and entries of ``Q``'s diagonal blocks.
    r_index, r_value : ndarray, shape (N^2 + L M^2,)
        Flat indices into ``(m, m)`` and entries of ``R``'s diagonal blocks.
    r_f : ndarray, shape (N, N)
        Joint feedback covariance (used by the Joseph form).
    r_c : ndarray, shape (M, M)
        Command covariance (used by the Joseph form).
    integrator : ndarray, shape (M, n)
        The p rows of ``F``: ``[I, dt I, 0, ..., 0]`` (the only rows of ``F`` that are not a copy).
    integrator_t : ndarray, shape (n, M)
        Its transpose, C-contiguous.
    q, r : ndarray, shapes (n, n) and (m, m)
        ``Q`` and ``R`` (block diagonal; the off-block zeros add exactly).
    output : ndarray, shape (M, n)
        Eq. 19 as a matrix: ``p[k+d_c+1] = output @ x = p + dt * (sum of the velocity slots)``.
    box_lower, box_upper : ndarray, shape (M,) or None
        The control box if ``constrain_to_box``, else None.
    joint_lower, joint_upper : ndarray, shape (N,) or None
        The joint limits if ``clip_output``, else None.
    linear_origin, linear_weights : ndarray or None
        ``q0`` ``(N,)`` and ``W`` ``(N, M)`` when the map is exactly a
        :class:`~sshc.synergy.linear.LinearSynergy` (then ``G`` and ``dG/dp`` are evaluated inline,
        with the same operations as the map's own methods), else None.
    dense_transition : bool
        True if ``n <= DENSE_TRANSITION_MAX``: the prediction multiplies by ``transition`` instead
        of gathering blocks.
    transition, transition_t : ndarray, shape (n, n)
        ``F`` and ``F^T`` (C-contiguous).
    reduced : bool
        True if the update uses the feedback as a direct measurement of p (``H = I``; see the
        module docstring). Then the three fields below are set, else they are None.
    y_map : ndarray, shape (M, N) or None
        ``T = R_y W^T R_f^{-1}``: ``y = T p'_f - y_offset`` estimates p from the feedback.
    y_offset : ndarray, shape (M,) or None
        ``T q0``.
    r_reduced : ndarray, shape (n, n) or None
        ``R' = blockdiag(R_y, R_c, ..., R_c)``, the covariance of ``[y, v_c window]``.
    q_plus_r : ndarray, shape (n, n) or None
        ``Q + R'``, added to ``F P F^T`` to give ``S``.
    innovation_map : ndarray, shape (2 n + 1, L M + M + N + n + 1) or None
        Maps ``u = [old window, v_c[k], p'_f[k], x, 1]`` to ``[z - F x, z, 1]`` with ``z = [T p'_f -
        T q0, new window]`` (the window rows are exact copies: one 1 per row; so is the last row).
    small_innovation_map : ndarray, shape (2 n, L M + M + N + n + 1) or None
        Its first ``2 n`` rows (``[nu, z]``), for :func:`_small_reduced_step`.
    rhs_template : ndarray, shape (n + 2, n) or None
        ``R'`` above two zero rows: :func:`_small_reduced_step`'s right-hand side ``[R' ; nu^T ;
        z^T]`` starts as a copy.
    r_augmented : ndarray, shape (n + 1, n + 1) or None
        ``[[R', 0], [0, 0]]``: subtracting ``[Y | y]^T [Y | y]`` from it gives ``P+`` and ``-Y^T y``.
    split : int
        0, or (reduced update with ``n >= SPLIT_SOLVE_MIN``) the block boundary ``h`` near ``n / 2``
        at which the triangular solve is split (see :func:`_split_solve`).
    solve2_template : ndarray, shape (n - h, n + 1) or None
        ``[0 | R'[h:, h:] | 0]`` (the ``h`` leading columns and the last one zero).
    output_augmented : ndarray, shape (M + 1, n + 1) or None
        ``[[output, 0], [0, 1]]``: maps ``[x, 1]`` to ``[output @ x, 1]``.
    box_lower_augmented, box_upper_augmented : ndarray, shape (M + 1,) or None
        The control box with a last entry 1 (so that clipping keeps the trailing 1), if
        ``constrain_to_box``.
    weights_augmented : ndarray, shape (N, M + 1) or None
        ``[W | q0]``: maps ``[p, 1]`` to ``q0 + W p`` in one product.
    factor_memo : FactorMemo
        The reduced update's factor of ``S`` for the last prior covariance (see
        :class:`FactorMemo`): the one mutable member, a memo that never changes a result.
    """

    n_controls: int
    n_joints: int
    n_slots: int
    n_state: int
    n_meas: int
    dt: float
    shift: bool
    source: IndexArray
    source_2d: IndexArray
    q_index: IndexArray
    q_value: FloatArray
    r_index: IndexArray
    r_value: FloatArray
    r_f: FloatArray
    r_c: FloatArray
    integrator: FloatArray
    integrator_t: FloatArray
    q: FloatArray
    r: FloatArray
    output: FloatArray
    box_lower: FloatArray | None
    box_upper: FloatArray | None
    joint_lower: FloatArray | None
    joint_upper: FloatArray | None
    linear_origin: FloatArray | None
    linear_weights: FloatArray | None
    dense_transition: bool
    transition: FloatArray
    transition_t: FloatArray
    reduced: bool
    y_map: FloatArray | None
    y_offset: FloatArray | None
    r_reduced: FloatArray | None
    q_plus_r: FloatArray | None
    innovation_map: FloatArray | None
    small_innovation_map: FloatArray | None
    rhs_template: FloatArray | None
    r_augmented: FloatArray | None
    split: int
    solve2_template: FloatArray | None
    output_augmented: FloatArray | None
    box_lower_augmented: FloatArray | None
    box_upper_augmented: FloatArray | None
    weights_augmented: FloatArray | None
    factor_memo: FactorMemo = field(default_factory=FactorMemo, compare=False, repr=False)


def feedback_as_position(
    weights: FloatArray,
    r_f: FloatArray,
    max_condition: float = REDUCED_MAX_CONDITION,
    max_variance: float = REDUCED_MAX_VARIANCE,
) -> tuple[FloatArray, FloatArray] | None:
    """``(T, R_y)`` of the feedback's generalised-least-squares estimate of p, or None.

    For ``q = q0 + W p + e``, ``e ~ N(0, R_f)``: ``R_y = (W^T R_f^{-1} W)^{-1}`` ``(M, M)`` and ``T =
    R_y W^T R_f^{-1}`` ``(M, N)``, computed with Cholesky solves. None if ``W`` ``(N, M)`` has fewer
    rows than columns, ``W^T R_f^{-1} W`` is not positive definite with a condition number of at
    most ``max_condition``, or an entry of ``R_y`` exceeds ``max_variance`` (then the feedback does
    not determine p well enough for the reduced update to be as accurate as the full one).
    """
    n_joints, m = weights.shape
    if n_joints < m:
        return None
    rf_weights = cho_solve(cho_factor(r_f, lower=True), weights)  # R_f^{-1} W
    info = weights.T @ rf_weights
    info = 0.5 * (info + info.T)
    eig = np.linalg.eigvalsh(info)
    if not (np.all(np.isfinite(eig)) and eig[0] > 0.0 and eig[-1] <= max_condition * eig[0]):
        return None
    factor = cho_factor(info, lower=True)
    r_y = cho_solve(factor, np.eye(m))
    r_y = 0.5 * (r_y + r_y.T)
    if not np.max(np.abs(r_y)) <= max_variance:
        return None
    t_map = cho_solve(factor, rf_weights.T)  # (W^T R_f^{-1} W)^{-1} W^T R_f^{-1}
    return t_map, r_y


def _build_plan(params: SSHCParams) -> FastPlan:
    m, n_joints, n_slots, n = params.n_controls, params.n_joints, params.n_slots, params.n_state
    dt = float(params.dt)
    source = transition_source(m, n_slots, params.transition == "shift")
    integrator = np.zeros((m, n))
    integrator[:, :m] = np.eye(m)
    integrator[:, m : 2 * m] = dt * np.eye(m)
    output = np.tile(dt * np.eye(m), (1, 1 + n_slots))
    output[:, :m] = np.eye(m)
    g = params.synergy
    linear = type(g) is LinearSynergy
    box, limits = g.control_box, g.joint_limits
    f = np.array(params.F, dtype=np.float64)
    reduction = feedback_as_position(np.asarray(g.weights), params.r_f) if linear else None  # type: ignore[attr-defined]
    names = (
        "y_map",
        "y_offset",
        "r_reduced",
        "q_plus_r",
        "innovation_map",
        "small_innovation_map",
        "rhs_template",
        "r_augmented",
        "solve2_template",
        "output_augmented",
        "box_lower_augmented",
        "box_upper_augmented",
        "weights_augmented",
    )
    reduced: dict[str, FloatArray | None] = dict.fromkeys(names)
    split = m * ((n // m) // 2) if reduction is not None and n >= SPLIT_SOLVE_MIN else 0
    if reduction is not None:
        y_map, r_y = reduction
        origin = np.asarray(g.origin, dtype=np.float64)  # type: ignore[attr-defined]
        weights = np.asarray(g.weights, dtype=np.float64)  # type: ignore[attr-defined]
        y_offset = y_map @ origin
        r_reduced = np.zeros((n, n))
        r_reduced.reshape(-1)[block_diagonal_flat_indices(m, m, n_slots)] = block_diagonal_values(
            r_y, params.r_c, n_slots
        )
        # u = [old window (L M), v_c (M), p'_f (N), x (n), 1]; rows 0..n-1 give nu, n..2n-1 give z
        # and row 2n the trailing 1.
        width = n_slots * m + m
        c_fb, c_x, c_one = width, width + n_joints, width + n_joints + n
        z_map = np.zeros((n, c_one + 1))
        z_map[:m, c_fb:c_x] = y_map
        z_map[:m, c_one] = -y_offset
        z_map[m:, m:width] = np.eye(n - m)
        nu_map = z_map.copy()
        nu_map[:, c_x:c_one] = -f
        one_row = np.zeros((1, c_one + 1))
        one_row[0, c_one] = 1.0
        r_augmented = np.zeros((n + 1, n + 1))
        r_augmented[:n, :n] = r_reduced
        output_augmented = np.zeros((m + 1, n + 1))
        output_augmented[:m, :n] = output
        output_augmented[m, n] = 1.0
        reduced.update(
            y_map=y_map,
            y_offset=y_offset,
            r_reduced=r_reduced,
            q_plus_r=np.array(params.Q) + r_reduced,
            innovation_map=np.concatenate([nu_map, z_map, one_row]),
            small_innovation_map=np.concatenate([nu_map, z_map]),
            rhs_template=np.concatenate([r_reduced, np.zeros((2, n))]),
            r_augmented=r_augmented,
            output_augmented=output_augmented,
            weights_augmented=np.concatenate([weights, origin[:, None]], axis=1),
        )
        if params.constrain_to_box:
            reduced["box_lower_augmented"] = np.append(np.asarray(box.lower, dtype=np.float64), 1.0)
            reduced["box_upper_augmented"] = np.append(np.asarray(box.upper, dtype=np.float64), 1.0)
        if split:
            solve2 = np.zeros((n - split, n + 1))
            solve2[:, split:n] = r_reduced[split:, split:]
            reduced["solve2_template"] = solve2
    arrays: dict[str, Any] = {
        "source": source,
        "source_2d": source[:, None] * n + source[None, :],
        "q_index": block_diagonal_flat_indices(m, m, n_slots),
        "q_value": block_diagonal_values(params.q_p, params.q_v, n_slots),
        "r_index": block_diagonal_flat_indices(n_joints, m, n_slots),
        "r_value": block_diagonal_values(params.r_f, params.r_c, n_slots),
        "integrator": integrator,
        "integrator_t": np.ascontiguousarray(integrator.T),
        "q": np.array(params.Q, dtype=np.float64),
        "r": np.array(params.R, dtype=np.float64),
        "output": output,
        "box_lower": np.array(box.lower) if params.constrain_to_box else None,
        "box_upper": np.array(box.upper) if params.constrain_to_box else None,
        "joint_lower": np.array(limits.lower) if params.clip_output else None,
        "joint_upper": np.array(limits.upper) if params.clip_output else None,
        "linear_origin": np.array(g.origin) if linear else None,  # type: ignore[attr-defined]
        "linear_weights": np.array(g.weights) if linear else None,  # type: ignore[attr-defined]
        "transition": f,
        "transition_t": np.ascontiguousarray(f.T),
        **reduced,
    }
    for value in arrays.values():
        if value is not None:
            value.flags.writeable = False
    return FastPlan(
        n_controls=m,
        n_joints=n_joints,
        n_slots=n_slots,
        n_state=n,
        n_meas=params.n_measurement,
        dt=dt,
        shift=params.transition == "shift",
        r_f=params.r_f,
        r_c=params.r_c,
        dense_transition=n <= DENSE_TRANSITION_MAX,
        reduced=reduction is not None,
        split=split,
        **arrays,
    )


# id(params) -> (weak reference to params, plan). The weak reference's callback drops the entry when
# the params object dies, so an id reused by a later object can never see a stale plan.
_PLANS: dict[int, tuple[weakref.ref[SSHCParams], FastPlan]] = {}


def fast_plan(params: SSHCParams) -> FastPlan:
    """The :class:`FastPlan` of ``params``, computed on first use and memoised per params object."""
    key = id(params)
    entry = _PLANS.get(key)
    if entry is not None and entry[0]() is params:
        return entry[1]
    plan = _build_plan(params)

    def forget(_ref: weakref.ref[SSHCParams], key: int = key) -> None:
        _PLANS.pop(key, None)

    _PLANS[key] = (weakref.ref(params, forget), plan)
    return plan
