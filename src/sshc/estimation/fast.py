"""A structure-aware SSHC step, numerically equivalent to the dense :func:`sshc.estimation.ekf.sshc_step`.

The dense reference forms ``F P F^T``, ``H P H^T`` and the Joseph product with full matrices. The SSHC
model is much sparser than that (see :mod:`sshc.estimation.model`):

* ``F`` is a block permutation (identity for ``"paper"``, a one-slot shift of the velocity window
  for ``"shift"``) except its p rows, the integrator rows ``A = [I, dt I, 0, ...]``. ``F P F^T`` is
  therefore a row gather of ``P`` with its first M rows replaced by ``A P``, then the same on the
  columns. The mean rides along as an extra row (``[P ; x^T]`` is transformed as one array), so
  the whole prediction is four array operations, two of them rank-M products (see :func:`_predict`).
* ``Q`` and ``R`` are block diagonal; they are added as stored (their off-block zeros add exactly,
  and one whole-array addition is cheaper than scattering the blocks at these sizes).
* ``H = blockdiag(J, I)`` with ``J = dG/dp`` of shape ``(N, M)``: ``P H^T`` is ``P[:, :M] J^T`` next
  to ``P[:, M:]``, and ``H P H^T`` needs one more ``(N, M)`` product; no identity is multiplied.

Covariance update
-----------------
With ``S = H P H^T + R = U^T U`` (Cholesky, LAPACK ``dpotrf``) and ``W = U^{-T} H P`` (one
triangular solve, ``dtrtrs``), the optimal-gain posterior is ``P+ = P - W^T W`` and the mean is ``x+
= x + W^T U^{-T} (z - h)``; the innovation rides along as an extra right-hand side of the same
solve, and ``[P ; x^T] - [W^T ; (U^{-T}(h - z))^T] W`` yields ``P+`` (before symmetrisation) and
``x+`` from one product and one subtraction. This ``"factored"`` form is the default. It is
algebraically identical to the Joseph form ``(I - K H) P (I - K H)^T + K R K^T`` whenever ``K = P
H^T S^{-1}`` (both reduce to ``P - P H^T S^{-1} H P``). It is numerically safe because ``P - W^T W``
is exactly the trailing block that a Cholesky factorisation of the joint covariance ``[[S, H P], [P
H^T, P]]`` computes after eliminating ``S``. That elimination is backward stable: the computed
``P+`` is the exact Schur complement of a joint covariance perturbed by ``O(eps)`` relative to its
Cholesky factors. So it stays symmetric positive semi-definite as long as that joint matrix is not
within rounding of being singular. The usual objection to ``P - K H P``, that an inaccurate
separately computed ``K`` pushes its error into ``P`` at first order, does not apply: no ``K`` is
formed, and no explicit inverse either. ``covariance_form="joseph"`` instead computes the Joseph
form itself, with the structure (``I - K H`` assembled from ``K``'s blocks, ``K R K^T`` from ``R``'s
blocks), for callers who want the textbook form. In the tests both agree with the dense Joseph form
to 1e-9.

Derived index arrays and constants for a given :class:`~sshc.estimation.model.SSHCParams` are
computed once and memoised per params object (weakly referenced, so the cache never keeps
parameters alive). The plan holds read-only constants only: every array a step writes is allocated
by that step, so the function is pure and re-entrant, and the returned arrays share memory with
nothing else (the posterior mean is a row of the step's own product buffer, disjoint from ``P+``).

Cost: at the paper's size the step is bound by the fixed cost of ~30 numpy calls (about half a
microsecond each) and two LAPACK wrappers; at n = 60 by ``dpotrf`` and ``dtrtrs`` on the
``m x m`` innovation covariance. :mod:`sshc.estimation.compiled` removes the call overhead.
"""

from __future__ import annotations

import weakref
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray
from scipy.linalg.lapack import dpotrf, dtrtrs

from sshc._validate import FloatArray
from sshc.estimation.ekf import GaussianState, SSHCState
from sshc.estimation.model import SSHCParams
from sshc.synergy.base import forward_difference_jacobian
from sshc.synergy.linear import LinearSynergy

__all__ = ["CovarianceForm", "FastPlan", "fast_plan", "fast_sshc_step"]

CovarianceForm = Literal["factored", "joseph"]
IndexArray = NDArray[np.intp]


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


def _predict(plan: FastPlan, x_prev: FloatArray, p_prev: FloatArray) -> FloatArray:
    """``[F P F^T + Q ; (F x)^T]`` as one new ``(n + 1, n)`` array, by block gathers.

    ``F`` copies every coordinate from ``source`` except the p rows, which are the integrator rows
    ``A = [I, dt I, 0, ...]``. So ``F [P ; x^T]`` on the rows is a gather of P's rows with the first
    M rows replaced by ``A P``, and the same on the columns of the stacked ``(n + 1, n)`` array
    gives ``F P F^T`` above ``(F x)^T``: four array operations, two of them rank-M products, whatever
    n. The Q blocks are then added (Q's off-block zeros add exactly).
    """
    m, n, src = plan.n_controls, plan.n_state, plan.source
    rows = np.empty((n + 1, n))
    p_prev.take(src, axis=0, out=rows[:n], mode="wrap")  # indices are in range; "wrap" avoids a buffer
    np.matmul(plan.integrator, p_prev, out=rows[:m])
    rows[n] = x_prev
    both = rows.take(src, axis=1, mode="wrap")
    np.matmul(rows, plan.integrator_t, out=both[:, :m])
    np.add(both[:n], plan.q, out=both[:n])
    return both


def _jacobian(params: SSHCParams, p: FloatArray) -> tuple[FloatArray, FloatArray]:
    """``G(p)`` ``(N,)`` and ``dG/dp`` ``(N, M)``, exactly as the dense measurement model gets them."""
    g = params.synergy
    g_p = np.asarray(g(p), dtype=np.float64)
    jac = g.jacobian(p)
    if jac is None:
        jac = forward_difference_jacobian(g, p, g_p, params.jacobian_step)
    return g_p, np.asarray(jac, dtype=np.float64)


def _update(
    params: SSHCParams,
    plan: FastPlan,
    prior: FloatArray,
    feedback: FloatArray,
    old_commands: FloatArray,
    command: FloatArray,
    form: CovarianceForm,
) -> tuple[FloatArray, FloatArray]:
    """Measurement update on ``prior = [P ; x^T]`` (from :func:`_predict`; not modified).

    The command window is the old window shifted by one with ``command`` appended; it is read in
    place and never assembled here.
    """
    m, n_joints, n, n_meas = plan.n_controls, plan.n_joints, plan.n_state, plan.n_meas
    p, x = prior[:n], prior[n]
    # Rows 0..n-1 hold P H^T and row n the negated innovation h - z; transposed this is the F-ordered
    # right-hand side [H P | h - z] that LAPACK wants, so one triangular solve serves gain and mean.
    rhs = np.empty((n + 1, n_meas))
    rhs[:, n_joints:] = prior[:, m:]  # P's velocity columns, and x's velocity slots in row n
    origin, weights = plan.linear_origin, plan.linear_weights
    if origin is not None and weights is not None:
        jac = weights
        # Row n of [P ; x^T] J^T is (W p)^T, so h - z = W p + (q0 - p'_f) needs one more addition,
        # with the operations of LinearSynergy.__call__ up to the order of the two additions.
        np.matmul(prior[:, :m], jac.T, out=rhs[:, :n_joints])
        rhs[n, :n_joints] += origin - feedback
    else:
        g_p, jac = _jacobian(params, x[:m])
        np.matmul(p[:, :m], jac.T, out=rhs[:n, :n_joints])
        np.subtract(g_p, feedback, out=rhs[n, :n_joints])
    # z's command part is the new window [old[1:], command].
    tail = rhs[n, n_joints:]
    np.subtract(tail[:-m], old_commands.reshape(-1)[m:], out=tail[:-m])
    np.subtract(tail[-m:], command, out=tail[-m:])

    # S = H (P H^T) + R; H's velocity rows are the identity, so those rows of S are rows of P H^T.
    s = np.empty((n_meas, n_meas))
    np.matmul(jac, rhs[:m], out=s[:n_joints])
    s[n_joints:] = rhs[m:n]
    np.add(s, plan.r, out=s)

    # s.T is F-contiguous, so LAPACK factors it in place; its upper triangle is s's lower one, the
    # triangle the dense reference factors. S = U^T U.
    u, info = dpotrf(s.T, lower=0, clean=0, overwrite_a=1)
    if info != 0:
        raise np.linalg.LinAlgError(f"innovation covariance S is not positive definite (dpotrf info={info})")
    sol, info = dtrtrs(u, rhs.T, lower=0, trans=1, overwrite_b=1)  # U^{-T} [H P | h - z]
    if info != 0:
        raise np.linalg.LinAlgError(f"triangular solve failed (dtrtrs info={info})")
    w_t = sol.T  # C-contiguous (n + 1, m): rows 0..n-1 are W^T, row n is U^{-T} (h - z)

    if form == "factored":
        # [W^T ; (U^{-T}(h - z))^T] W = [W^T W ; -(K (z - h))^T] with K = W^T U^{-T}, and
        # [P ; x^T] minus that is [P - K S K^T ; x_post^T]: both results from two array operations.
        post = w_t @ w_t[:n].T  # a new (n + 1, n) array
        np.subtract(prior, post, out=post)
        x_post = post[n]  # a row of this step's own new array: aliased with nothing else returned
        cov = post[:n]
    elif form == "joseph":
        x_post = x - w_t[:n] @ w_t[n]
        cov = _joseph(plan, p, jac, u, sol[:, :n])
    else:
        raise ValueError(f"covariance_form: must be 'factored' or 'joseph', got {form!r}")
    out = cov + cov.T
    out *= 0.5
    return x_post, out


def _joseph(plan: FastPlan, p: FloatArray, jac: FloatArray, u: FloatArray, w: FloatArray) -> FloatArray:
    """``(I - K H) P (I - K H)^T + K R K^T`` with ``K`` from ``W = U^{-T} H P`` and H's, R's blocks."""
    m, n_joints, n, n_slots = plan.n_controls, plan.n_joints, plan.n_state, plan.n_slots
    k_t, info = dtrtrs(u, w, lower=0, trans=0, overwrite_b=0)  # K^T = U^{-1} W = S^{-1} H P
    if info != 0:
        raise np.linalg.LinAlgError(f"triangular solve failed (dtrtrs info={info})")
    gain = k_t.T  # (n, m), C-contiguous
    # I - K H: H = blockdiag(J, I), so K H = [K_f J, K_c].
    a = np.empty((n, n))
    np.matmul(gain[:, :n_joints], jac, out=a[:, :m])
    a[:, m:] = gain[:, n_joints:]
    np.negative(a, out=a)
    a.reshape(-1)[:: n + 1] += 1.0
    # K R with R = blockdiag(R_f, R_c, ..., R_c): one (N, N) product and L (M, M) ones, batched.
    kr = np.empty((n, plan.n_meas))
    np.matmul(gain[:, :n_joints], plan.r_f, out=kr[:, :n_joints])
    kr[:, n_joints:] = (gain[:, n_joints:].reshape(n, n_slots, m) @ plan.r_c).reshape(n, n_slots * m)
    post = (a @ p) @ a.T
    post += kr @ gain.T
    return post


def fast_sshc_step(
    params: SSHCParams,
    state: SSHCState,
    feedback: FloatArray,
    command: FloatArray,
    *,
    covariance_form: CovarianceForm = "factored",
) -> tuple[SSHCState, FloatArray]:
    """One SSHC step at time k, same semantics and types as :func:`sshc.estimation.ekf.sshc_step`.

    Parameters
    ----------
    params : SSHCParams
        The model; its derived index arrays are memoised (see :func:`fast_plan`).
    state : SSHCState
        State after step k-1: belief ``x`` ``(n,)``, ``P`` ``(n, n)`` (symmetric), window ``(L, M)``.
    feedback : ndarray, shape (N,)
        ``p'_f[k]``, the joint feedback received at k.
    command : ndarray, shape (M,)
        ``v_c[k]``, the user's command velocity at k.
    covariance_form : {"factored", "joseph"}
        How the posterior covariance is formed; see the module docstring. Both agree with the dense
        Joseph form to rounding.

    Returns
    -------
    (SSHCState, ndarray of shape (N,))
        The state after step k (new arrays; the inputs are not modified) and the joint command
        ``p'_c[k]``.

    Raises
    ------
    NotImplementedError
        If ``params.adaptive`` is set: the adaptive process noise of the dense step is not
        implemented here, and silently running the fixed-``Q`` filter instead would be wrong.
    numpy.linalg.LinAlgError
        If the innovation covariance is not numerically positive definite.
    """
    if getattr(params, "adaptive", None) is not None:
        raise NotImplementedError("fast_sshc_step: params.adaptive is not supported; use ekf.sshc_step")
    plan = fast_plan(params)
    old = state.commands
    commands = np.empty_like(old)
    commands[:-1] = old[1:]
    commands[-1] = command
    prior = _predict(plan, state.belief.x, state.belief.P)
    x, p = _update(params, plan, prior, feedback, old, command, covariance_form)
    m = plan.n_controls
    lower, upper = plan.box_lower, plan.box_upper
    if lower is not None and upper is not None:
        # The dense step's projection of the position onto the control box (P unchanged);
        # maximum-then-minimum is what np.clip computes, without its dispatch cost.
        head = x[:m]
        np.minimum(np.maximum(head, lower, out=head), upper, out=head)
    return SSHCState(GaussianState(x, p), commands), _joint_command(params, plan, x)


def _joint_command(params: SSHCParams, plan: FastPlan, x: FloatArray) -> FloatArray:
    """:func:`sshc.estimation.ekf.joint_command` (Eq. 18-19) with the plan's precomputed pieces."""
    position = plan.output @ x  # p + dt * (sum of the velocity slots), Eq. 19
    lower, upper = plan.box_lower, plan.box_upper
    if lower is not None and upper is not None:
        np.minimum(np.maximum(position, lower, out=position), upper, out=position)
    origin, weights = plan.linear_origin, plan.linear_weights
    if origin is not None and weights is not None:
        q = origin + weights @ position
    else:
        q = np.asarray(params.synergy(position), dtype=np.float64)
    j_lower, j_upper = plan.joint_lower, plan.joint_upper
    if j_lower is not None and j_upper is not None:
        q = np.minimum(np.maximum(q, j_lower), j_upper)
    return q
