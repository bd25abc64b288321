"""A structure-aware SSHC step, numerically equivalent to the dense :func:`sshc.estimation.ekf.sshc_step`.

The dense reference forms ``F P F^T``, ``H P H^T`` and the Joseph product with full matrices. The SSHC
model is much sparser than that (see :mod:`sshc.estimation.model`):

* ``F`` is a block permutation (identity for ``"paper"``, a one-slot shift of the velocity window
  for ``"shift"``) plus the integrator block ``dt I`` in the p row. ``F P F^T`` is therefore a
  gather of blocks of ``P`` and a rank-``M`` correction of its first block row and column.
* ``Q`` and ``R`` are block diagonal; only their diagonal blocks are added.
* ``H = blockdiag(J, I)`` with ``J = dG/dp`` of shape ``(N, M)``: ``P H^T`` is ``P[:, :M] J^T`` next
  to ``P[:, M:]``, and ``H P H^T`` needs one more ``(N, M)`` product; no identity is multiplied.

Covariance update
-----------------
With ``S = H P H^T + R = U^T U`` (Cholesky, LAPACK ``dpotrf``) and ``W = U^{-T} H P`` (one
triangular solve, ``dtrtrs``), the optimal-gain posterior is ``P+ = P - W^T W`` and the mean is
``x+ = x + W^T U^{-T} (z - h)``; the innovation rides along as an extra right-hand side of the same
solve. This ``"factored"`` form is the default. It is algebraically identical to the Joseph form
``(I - K H) P (I - K H)^T + K R K^T`` whenever ``K = P H^T S^{-1}`` (both reduce to
``P - P H^T S^{-1} H P``). It is numerically safe because ``P - W^T W`` is exactly the trailing block
that a Cholesky factorisation of the joint covariance ``[[S, H P], [P H^T, P]]`` computes after
eliminating ``S``. That elimination is backward stable: the computed ``P+`` is the exact Schur
complement of a joint covariance perturbed by ``O(eps)`` relative to its Cholesky factors. So it
stays symmetric positive semi-definite as long as that joint matrix is not within rounding of being
singular. The usual objection to ``P - K H P``, that an inaccurate separately computed ``K``
pushes its error into ``P`` at first order, does not apply: no ``K`` is formed, and no explicit
inverse either. ``covariance_form="joseph"`` instead computes the Joseph form itself, with the
structure (``I - K H`` assembled from ``K``'s blocks, ``K R K^T`` from ``R``'s blocks), for callers
who want the textbook form. In the tests both agree with the dense Joseph form to 1e-9.

Derived index arrays for a given :class:`~sshc.estimation.model.SSHCParams` are computed once and
memoised per params object (weakly referenced, so the cache never keeps parameters alive).
"""

from __future__ import annotations

import weakref
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray
from scipy.linalg.lapack import dpotrf, dtrtrs

from sshc._validate import FloatArray
from sshc.estimation.ekf import GaussianState, SSHCState, joint_command
from sshc.estimation.model import SSHCParams
from sshc.synergy.base import forward_difference_jacobian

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
    """Index arrays and constants of one :class:`SSHCParams`, derived once.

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


def _build_plan(params: SSHCParams) -> FastPlan:
    m, n_joints, n_slots, n = params.n_controls, params.n_joints, params.n_slots, params.n_state
    source = transition_source(m, n_slots, params.transition == "shift")
    arrays: dict[str, Any] = {
        "source": source,
        "source_2d": source[:, None] * n + source[None, :],
        "q_index": block_diagonal_flat_indices(m, m, n_slots),
        "q_value": block_diagonal_values(params.q_p, params.q_v, n_slots),
        "r_index": block_diagonal_flat_indices(n_joints, m, n_slots),
        "r_value": block_diagonal_values(params.r_f, params.r_c, n_slots),
    }
    for value in arrays.values():
        value.flags.writeable = False
    return FastPlan(
        n_controls=m,
        n_joints=n_joints,
        n_slots=n_slots,
        n_state=params.n_state,
        n_meas=params.n_measurement,
        dt=float(params.dt),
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


def _predict(plan: FastPlan, x_prev: FloatArray, p_prev: FloatArray) -> tuple[FloatArray, FloatArray]:
    """``x = F x`` and ``P = F P F^T + Q`` by block gathers; returns new arrays.

    With ``F = S + E`` (selection plus the integrator, see :func:`transition_source`)
    ``F P F^T = S P S^T + C + C^T`` where ``C`` is nonzero only in the p rows:
    ``C[:M] = dt P[v0, src]`` with half of ``dt^2 P[v0, v0]`` in its p-p corner, so that ``C + C^T``
    carries the whole ``E P E^T`` term. ``S P S^T`` is a single gather with precomputed flat indices.
    """
    m, dt, src = plan.n_controls, plan.dt, plan.source
    x = x_prev.take(src)
    x[:m] += dt * x_prev[m : 2 * m]
    p = p_prev.take(plan.source_2d)  # S P S^T, a new C-ordered (n, n) array
    c = p_prev[m : 2 * m].take(src, axis=1)
    c *= dt
    c[:, :m] += (0.5 * dt * dt) * p_prev[m : 2 * m, m : 2 * m]
    p[:m] += c
    p[:, :m] += c.T
    # Off the p-p corner the two additions above round identically, so P stays exactly symmetric
    # there; the corner may differ from its transpose in the last bit, which the update's final
    # symmetrisation removes (the prior itself is never returned).
    # take/put: cheaper than fancy-index += for these few hundred entries, and equivalent (no repeats).
    flat = p.reshape(-1)
    flat.put(plan.q_index, flat.take(plan.q_index) + plan.q_value)
    return x, p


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
    x: FloatArray,
    p: FloatArray,
    feedback: FloatArray,
    commands: FloatArray,
    form: CovarianceForm,
) -> tuple[FloatArray, FloatArray]:
    """Measurement update on the prior ``(x, p)``; ``p`` belongs to the caller and is not modified."""
    m, n_joints, n, n_meas = plan.n_controls, plan.n_joints, plan.n_state, plan.n_meas
    g_p, jac = _jacobian(params, x[:m])

    # Rows 0..n-1 hold P H^T, row n the innovation z - h; transposed this is the F-ordered right-hand
    # side [H P | z - h] that LAPACK wants, so one triangular solve serves both the gain and the mean.
    rhs = np.empty((n + 1, n_meas))
    np.matmul(p[:, :m], jac.T, out=rhs[:n, :n_joints])
    rhs[:n, n_joints:] = p[:, m:]
    np.subtract(feedback, g_p, out=rhs[n, :n_joints])
    np.subtract(commands.reshape(-1), x[m:], out=rhs[n, n_joints:])

    # S = H (P H^T) + R; H's velocity rows are the identity, so those rows of S are rows of P H^T.
    s = np.empty((n_meas, n_meas))
    np.matmul(jac, rhs[:m], out=s[:n_joints])
    s[n_joints:] = rhs[m:n]
    flat = s.reshape(-1)
    flat.put(plan.r_index, flat.take(plan.r_index) + plan.r_value)

    # s.T is F-contiguous, so LAPACK factors it in place; its upper triangle is s's lower one, the
    # triangle the dense reference factors. S = U^T U.
    u, info = dpotrf(s.T, lower=0, clean=0, overwrite_a=1)
    if info != 0:
        raise np.linalg.LinAlgError(f"innovation covariance S is not positive definite (dpotrf info={info})")
    sol, info = dtrtrs(u, rhs.T, lower=0, trans=1, overwrite_b=1)  # U^{-T} [H P | z - h]
    if info != 0:
        raise np.linalg.LinAlgError(f"triangular solve failed (dtrtrs info={info})")
    w_t = sol.T  # C-contiguous (n + 1, m): rows 0..n-1 are W^T, row n is U^{-T} (z - h)

    x_post = x + w_t[:n] @ w_t[n]  # x + K (z - h), with K = W^T U^{-T}
    if form == "factored":
        post = w_t[:n] @ w_t[:n].T  # W^T W = K S K^T
        np.subtract(p, post, out=post)
    elif form == "joseph":
        post = _joseph(plan, p, jac, u, sol[:, :n])
    else:
        raise ValueError(f"covariance_form: must be 'factored' or 'joseph', got {form!r}")
    out = post + post.T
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
    commands = np.empty_like(state.commands)
    commands[:-1] = state.commands[1:]
    commands[-1] = command
    x_prior, p_prior = _predict(plan, state.belief.x, state.belief.P)
    x, p = _update(params, plan, x_prior, p_prior, feedback, commands, covariance_form)
    if params.constrain_to_box:
        # The same projection as the dense step: position onto the control box, P unchanged.
        m = params.n_controls
        np.clip(x[:m], params.synergy.control_box.lower, params.synergy.control_box.upper, out=x[:m])
    return SSHCState(GaussianState(x, p), commands), joint_command(params, x)
