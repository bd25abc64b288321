"""A structure-aware SSHC step, numerically equivalent to the dense :func:`sshc.estimation.ekf.sshc_step`.

The dense reference forms ``F P F^T``, ``H P H^T`` and the Joseph product with full matrices. The SSHC
model is much sparser than that (see :mod:`sshc.estimation.model`), and this module uses three of
its properties.

Prediction
----------
``F`` is a block selection (identity for ``"paper"``, a one-slot shift of the velocity window for
``"shift"``) except its p rows, the integrator rows ``A = [I, dt I, 0, ...]``. Up to
``n = DENSE_TRANSITION_MAX`` the prediction is the two products ``F P F^T`` with ``F`` stored
dense (two BLAS calls cost less than the index arithmetic); above it, ``F P F^T`` is a row gather of
``P`` with its first M rows replaced by ``A P``, then the same on the columns, with the mean riding
along as an extra row (:func:`_predict`: four array operations, two of them rank-M products).

Measurement: the feedback as a direct measurement of p
------------------------------------------------------
``z = [p'_f, v_c window]``, ``H = blockdiag(J, I)`` with ``J = dG/dp`` ``(N, M)``, and ``R =
blockdiag(R_f, R_c, ..., R_c)`` is block diagonal, so the joint update equals the update by the
feedback block and the command blocks taken one after the other, all linearised at the predicted
mean. The feedback depends on the state only through p. When ``G`` is a
:class:`~sshc.synergy.linear.LinearSynergy` ``q = q0 + W p`` whose ``W`` has full column rank, the
feedback's likelihood as a function of p is, up to a factor that does not depend on the state, that
of the M-dimensional generalised-least-squares estimate

``y = T (p'_f - q0) = p + e_y``,  ``e_y ~ N(0, R_y)``,  ``R_y = (W^T R_f^{-1} W)^{-1}``,
``T = R_y W^T R_f^{-1}``  (so ``T W = I``).

``[y, v_c window]`` therefore measures every state coordinate once: ``H = I_n`` and ``R' =
blockdiag(R_y, R_c, ..., R_c)``. The update is the textbook one with an identity measurement, ``S =
P + R'`` of size ``n = M (1 + L)`` instead of ``m = N + M L`` (the "Woodbury" saving: the N-joint
feedback costs M dimensions), and no product with H is formed at all. ``T``, ``T q0`` and ``R'`` are
computed once per params with Cholesky solves (no inverse in the step) and kept in the plan. This
``"reduced"`` path is used whenever it applies (linear map, ``N >= M``, ``W^T R_f^{-1} W`` with a
condition number below :data:`REDUCED_MAX_CONDITION`); otherwise, and for ``covariance_form="joseph"``,
the ``"general"`` path updates with the full ``z``, H and R:

* ``P H^T`` is ``P[:, :M] J^T`` next to ``P[:, M:]``, and ``H P H^T`` needs one more ``(N, M)``
  product; no identity is multiplied. ``Q`` and ``R`` are added as stored (their off-block zeros
  add exactly, and one whole-array addition is cheaper than scattering the blocks at these sizes).

Covariance update
-----------------
With ``S = H P H^T + R = U^T U`` (Cholesky, LAPACK ``dpotrf``) and ``W = U^{-T} H P`` (one
triangular solve, BLAS ``dtrsm``), the optimal-gain posterior is ``P+ = P - W^T W`` and the mean is
``x+ = x + W^T U^{-T} (z - h)``; the innovation rides along as an extra right-hand side of the same
solve, so one product ``[W^T ; (U^{-T}(z - h))^T] W`` yields ``W^T W`` and ``(K (z - h))^T``. This
``"factored"`` form is the default. It is
algebraically identical to the Joseph form ``(I - K H) P (I - K H)^T + K R K^T`` whenever ``K = P
H^T S^{-1}`` (both reduce to ``P - P H^T S^{-1} H P``). It is numerically safe because ``P - W^T W``
is exactly the trailing block that a Cholesky factorisation of the joint covariance ``[[S, H P], [P
H^T, P]]`` computes after eliminating ``S``. That elimination is backward stable: the computed
``P+`` is the exact Schur complement of a joint covariance perturbed by ``O(eps)`` relative to its
Cholesky factors. So it stays symmetric positive semi-definite as long as that joint matrix is not
within rounding of being singular. The usual objection to ``P - K H P``, that an inaccurate
separately computed ``K`` pushes its error into ``P`` at first order, does not apply: no ``K`` is
formed, and no explicit inverse either. The posterior is then symmetrised, ``(P+ + P+^T) / 2``, as
the dense reference does, so it is exactly symmetric. ``covariance_form="joseph"`` instead computes
the Joseph form itself on the general path, with the structure (``I - K H`` assembled from ``K``'s
blocks, ``K R K^T`` from ``R``'s blocks), for callers who want the textbook form. In the tests both
agree with the dense Joseph form to 1e-9.

The reduced path computes the same posterior from the noise side. With ``H = I`` the innovation is
``nu = z - x = (x_true - x) + e``, so ``[[S, R'], [R', R']]`` is the joint covariance of ``nu`` and
the measurement noise ``e``, and since ``x_true = z - e``: ``x+ = z - R' S^{-1} nu`` and ``P+ = R' -
R' S^{-1} R'`` (the same as ``x + P S^{-1} nu`` and ``P - P S^{-1} P``, because ``P = S - R'``). With
``Y = U^{-T} R'`` and ``y = U^{-T} nu``: ``P+ = R' - Y^T Y`` and ``x+ = z - Y^T y``. The right-hand
side ``R'`` is a constant of the plan, so the predicted covariance is never formed (only ``S``);
``Y^T Y`` is one symmetric BLAS product (``syrk``), so ``P+`` is exactly symmetric without a
symmetrising pass; and ``P+`` is again the Schur complement of ``S`` in a joint covariance, so the
argument above applies unchanged. Its rounding error is ``eps`` times ``|R'|``, which is why the
reduced path is used only while ``R_y`` stays below :data:`REDUCED_MAX_VARIANCE`.

The factor memo
---------------
In the reduced update ``S``, its factor and ``P+`` depend on the previous ``P`` and the plan's
constants only; with a fixed ``Q`` the covariance recursion does not depend on the data, and in
floating point it settles bit for bit on a fixed point or on a cycle of 2-4 values of rounding
(the benchmark's sizes: after 100-430 steps). The plan's :class:`FactorMemo` keeps ``(P, factor,
P+)`` of the last :data:`FACTOR_MEMO_SIZE` steps that factored ``S``; a step whose ``P`` is bit for
bit one of those skips the prediction of the covariance, the factorisation and (for ``n <=
SMALL_STATE_MAX``, from the second reuse on) the product for ``P+``, and makes the same calls on
the same numbers for the rest, so its result is the same bit for bit (tested). That is the
steady-state Kalman filter without its approximation: it is used exactly when the covariance has
stopped changing.

Derived index arrays and constants for a given :class:`~sshc.estimation.model.SSHCParams` are
computed once and memoised per params object (:mod:`sshc.estimation.fast_plan`; weakly referenced,
so the cache never keeps parameters alive). The plan holds read-only constants only: every array a
step writes is allocated by that step (the factor memo aside, which never changes a result), so the
function is pure and re-entrant, and the returned arrays share memory with nothing else (the
posterior mean is a row of the step's own product buffer, disjoint from ``P+``; the new command
window is a slice of the step's own measurement vector).

Cost and the three forms of the reduced step: up to ``n = SMALL_STATE_MAX`` the step is about
twenty numpy calls and two LAPACK/BLAS wrappers (:func:`_small_reduced_step`, upper factor ``S = U^T
U`` and a left-sided solve), each a fixed ~0.5-2 microseconds of dispatch, and the arithmetic is a
few percent of the total. Above it (:func:`_reduced_step`) the factor is the lower one, ``S = L
L^T``, and the solve right-sided, ``[R' ; nu^T] L^{-T}`` on the transposed right-hand side: at n of
about 50 OpenBLAS runs its right-sided ``dtrsm`` about twice as fast as the left-sided one and its
lower ``dpotrf`` faster than the upper. ``[Y | y]^T [Y | y]`` is then one symmetric product of size
``n + 1`` that holds ``Y^T Y`` and ``Y^T y`` together (``P+`` is the leading block of that array,
``x+`` is formed in the trailing ``[z, 1]`` of the innovation vector), and the output map uses the
trailing 1 (``[W | q0] [p, 1]``). The prediction stays two dense products with ``F`` up to
``DENSE_TRANSITION_MAX`` (cheaper there than the gathers' several calls); from
``SPLIT_SOLVE_MIN`` the solve is split at a block boundary near ``n / 2`` (:func:`_split_solve`),
which skips the known zeros of ``L^{-1} R'``. :mod:`sshc.estimation.compiled` removes the dispatch
cost at small sizes.
"""

from __future__ import annotations

from typing import Any, Literal

import numpy as np
from scipy.linalg.blas import dtrsm
from scipy.linalg.lapack import dpotrf, dtrtrs

from sshc._validate import FloatArray
from sshc.estimation.ekf import GaussianState, SSHCState
from sshc.estimation.fast_plan import (
    DENSE_TRANSITION_MAX,
    FACTOR_MEMO_SIZE,
    REDUCED_MAX_CONDITION,
    SMALL_STATE_MAX,
    SPLIT_SOLVE_MIN,
    FactorMemo,
    FastPlan,
    IndexArray,
    fast_plan,
    feedback_as_position,
)
from sshc.estimation.model import SSHCParams
from sshc.synergy.base import forward_difference_jacobian

# The plan's names are re-exported: they belong to this step's interface.
__all__ = [
    "DENSE_TRANSITION_MAX",
    "FACTOR_MEMO_SIZE",
    "REDUCED_MAX_CONDITION",
    "SMALL_STATE_MAX",
    "SPLIT_SOLVE_MIN",
    "CovarianceForm",
    "FactorMemo",
    "FastPlan",
    "IndexArray",
    "fast_plan",
    "fast_sshc_step",
    "feedback_as_position",
]

CovarianceForm = Literal["factored", "joseph"]

_ONE = np.ones(1)
_ONE.flags.writeable = False
_tuple_new = tuple.__new__


def _clip_by_extremes(a: FloatArray, lower: FloatArray, upper: FloatArray, out: FloatArray) -> FloatArray:
    return np.minimum(np.maximum(a, lower, out=out), upper, out=out)


# The ufunc behind np.clip (same results, NaN included), called without np.clip's Python wrapper,
# which costs more than the clipping at these sizes; maximum-then-minimum where it is not exposed.
_clip: Any = getattr(getattr(getattr(np, "_core", None), "umath", None), "clip", _clip_by_extremes)


def _predict(plan: FastPlan, x_prev: FloatArray, p_prev: FloatArray) -> FloatArray:
    """``[F P F^T + Q ; (F x)^T]`` as one new ``(n + 1, n)`` array.

    With ``plan.dense_transition`` these are two products with the dense ``F``. Otherwise by
    block gathers: ``F`` copies every coordinate from ``source`` except the p rows, which are the
    integrator rows ``A = [I, dt I, 0, ...]``. So ``F [P ; x^T]`` on the rows is a gather of P's
    rows with ``dt`` times the first velocity slot's rows added to the first M rows, and the same
    on the columns of the stacked ``(n + 1, n)`` array gives ``F P F^T`` above ``(F x)^T``: a few
    elementwise operations on ``n^2`` entries, no product. The Q blocks are then added (Q's
    off-block zeros add exactly).
    """
    m, n = plan.n_controls, plan.n_state
    if plan.dense_transition:
        both = np.empty((n + 1, n))
        f = plan.transition
        np.add(f.dot(p_prev).dot(plan.transition_t), plan.q, out=both[:n])
        f.dot(x_prev, out=both[n])
        return both
    src, dt = plan.source, plan.dt
    rows = np.empty((n + 1, n))
    p_prev.take(src, axis=0, out=rows[:n], mode="wrap")  # indices are in range; "wrap" avoids a buffer
    rows[n] = x_prev
    head = rows[:m]
    head += p_prev[m : 2 * m] * dt  # A P = P[p] + dt P[v0] (rows[:m] holds P[p]: src is 0..M-1 there)
    both = rows.take(src, axis=1, mode="wrap")
    both[:, :m] += rows[:, m : 2 * m] * dt  # ... and the same on the columns, x's row included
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
    belief = state.belief
    if plan.reduced and covariance_form == "factored":
        if plan.n_state <= SMALL_STATE_MAX:
            return _small_reduced_step(plan, belief.x, belief.P, state.commands, feedback, command)
        return _reduced_step(plan, belief.x, belief.P, state.commands, feedback, command)
    old = state.commands
    commands = np.empty_like(old)
    commands[:-1] = old[1:]
    commands[-1] = command
    prior = _predict(plan, belief.x, belief.P)
    x, p = _update(params, plan, prior, feedback, old, command, covariance_form)
    m = plan.n_controls
    lower, upper = plan.box_lower, plan.box_upper
    if lower is not None and upper is not None:
        # The dense step's projection of the position onto the control box (P unchanged);
        # maximum-then-minimum is what np.clip computes, without its dispatch cost.
        head = x[:m]
        np.minimum(np.maximum(head, lower, out=head), upper, out=head)
    return SSHCState(GaussianState(x, p), commands), _joint_command(params, plan, x)


def _split_solve(plan: FastPlan, chol: FloatArray, nu_z: FloatArray, h: int) -> FloatArray:
    """``[[P+, -Y^T y], [., .]]`` with ``[Y | y] = L^{-1} [R' | nu]`` solved in two halves.

    ``R'`` is block diagonal, so with ``L = [[L11, 0], [L21, L22]]`` split at a block boundary ``h``
    the first ``h`` rows of ``Y`` vanish outside their own columns: ``Y = [[Y11, 0], [Y21, Y22]]``
    with ``[Y11 | y1] = L11^{-1} [R'_1 | nu_1]`` and ``[Y21 | Y22 | y2] = L22^{-1} [-L21 Y11 | R'_2 |
    nu_2 - L21 y1]``. That is the same elimination as one solve, without the arithmetic on the
    known zeros: ``3 n^3 / 8`` triangular-solve flops instead of ``n^3`` (plus an ``n^3 / 4`` product,
    which BLAS does faster), and ``Y^T Y = [[Y11^T Y11, 0], [0, 0]] + [Y21 | Y22]^T [Y21 | Y22]`` is
    two symmetric products of ``5 n^3 / 8`` flops instead of ``n^3`` (``Y^T y`` likewise). Both
    solves are right-sided, as in :func:`_reduced_step`.
    """
    n = plan.n_state
    r_prime = plan.r_reduced
    c1 = np.concatenate((r_prime[:h, :h], nu_z[:h, None]), axis=1)  # type: ignore[index]  # [R'_1 | nu_1]
    dtrsm(1.0, chol[:h, :h], c1.T, 1, 1, 1, 0, 1)  # c1 = [Y11 | y1]
    coupling = chol[h:, :h].dot(c1)  # [L21 Y11 | L21 y1]
    c2 = plan.solve2_template.copy()  # type: ignore[union-attr]  # [0 | R'_2 | 0], C-ordered (n - h, n + 1)
    np.negative(coupling[:, :h], out=c2[:, :h])
    np.subtract(nu_z[h:n], coupling[:, h], out=c2[:, n])
    dtrsm(1.0, chol[h:, h:], c2.T, 1, 1, 1, 0, 1)  # c2 = [Y21 | Y22 | y2]
    g = np.matmul(c2.T, c2)  # BLAS syrk: exactly symmetric
    np.subtract(plan.r_augmented, g, out=g)  # type: ignore[arg-type]
    g1 = np.matmul(c1.T, c1)  # [[Y11^T Y11, Y11^T y1], [., .]], exactly symmetric
    g[:h, :h] -= g1[:h, :h]  # subtracted entry by entry: P+ stays exactly symmetric
    g[:h, n] -= g1[:h, h]
    return g


def _reduced_step(
    plan: FastPlan,
    x_prev: FloatArray,
    p_prev: FloatArray,
    old_commands: FloatArray,
    feedback: FloatArray,
    command: FloatArray,
) -> tuple[SSHCState, FloatArray]:
    """The whole step with the feedback as a direct measurement of p (``H = I``, module docstring).

    Used above ``SMALL_STATE_MAX`` (module docstring: lower factor, right-sided solve, one augmented
    symmetric product); every array it writes is allocated here. The returned
    mean and covariance are views of two of these arrays (``x+`` the head of ``[x+, 1]``, ``P+`` the
    leading block of an ``(n + 1, n + 1)`` array), disjoint from each other and from the window.
    """
    m, n = plan.n_controls, plan.n_state
    # u = [old window, v_c[k], p'_f[k], x, 1]: u[m : m + L m] is the new window, and one product
    # with the plan's (2n + 1, len(u)) matrix gives nu = z - F x, z = [T p'_f - T q0, new window], 1.
    u = np.concatenate((old_commands, command, feedback, x_prev, _ONE), axis=None)
    nu_z = plan.innovation_map.dot(u)  # type: ignore[union-attr]
    memo, key = plan.factor_memo, p_prev.tobytes()
    recent = memo.recent
    for entry in recent:
        if entry[0] == key:
            chol = entry[1]  # a recent step's P: the same S, and its factor (see FactorMemo)
            break
    else:
        # S = F P F^T + Q + R' (see _predict for the two ways of forming F P F^T).
        if plan.dense_transition:
            s = plan.transition.dot(p_prev).dot(plan.transition_t)
        else:
            src, dt = plan.source, plan.dt
            rows = p_prev.take(src, axis=0, mode="wrap")
            rows[:m] += p_prev[m : 2 * m] * dt
            s = rows.take(src, axis=1, mode="wrap")
            s[:m, :m] += rows[:m, m : 2 * m] * dt  # the upper triangle is all LAPACK reads
        s += plan.q_plus_r
        # s.T is F-contiguous, so LAPACK factors it in place: S = L L^T, L^T in s's upper triangle.
        chol, info = dpotrf(s.T, 1, 0, 1)
        if info != 0:
            raise np.linalg.LinAlgError(
                f"innovation covariance S is not positive definite (dpotrf info={info})"
            )
        # private to the memo: no returned array shares its memory
        memo.recent = ((key, chol, None), *recent[: FACTOR_MEMO_SIZE - 1])
    h = plan.split
    if h:
        g = _split_solve(plan, chol, nu_z, h)
    else:
        # c = [R' | nu], C-ordered: c.T is the Fortran-ordered [R' ; nu^T], and the right-sided
        # solve c.T <- c.T L^{-T} (faster in BLAS than the left-sided L^{-1} [R' | nu] at these
        # sizes) leaves c = L^{-1} [R' | nu] = [Y | y], with Y^T Y = R' S^{-1} R', Y^T y = R' S^{-1} nu.
        c: FloatArray = np.concatenate((plan.r_reduced, nu_z[:n, None]), axis=1)  # type: ignore[arg-type]
        dtrsm(1.0, chol, c.T, 1, 1, 1, 0, 1)
        # One symmetric product (BLAS syrk: one triangle computed and mirrored, so exactly symmetric)
        # gives [[Y^T Y, Y^T y], [y^T Y, y^T y]]; subtracted from [[R', 0], [0, 0]] it holds
        # P+ = R' - R' S^{-1} R' and -R' S^{-1} nu.
        g = np.matmul(c.T, c)
        np.subtract(plan.r_augmented, g, out=g)  # type: ignore[arg-type]
    p = g[:n, :n]
    x_one = nu_z[n:]  # [z, 1], becoming [x+, 1] in place
    x = x_one[:n]
    x += g[:n, n]  # x+ = z - R' S^{-1} nu
    lower, upper, j_limit = plan.box_lower_augmented, plan.box_upper_augmented, plan.joint_lower
    if lower is not None and upper is not None:
        head = x[:m]  # the dense step's projection onto the control box (P unchanged)
        _clip(head, lower[:m], upper[:m], out=head)
        position = plan.output_augmented.dot(x_one)  # type: ignore[union-attr]  # [Eq. 19, 1]
        _clip(position, lower, upper, out=position)
    else:
        position = plan.output_augmented.dot(x_one)  # type: ignore[union-attr]
    q = plan.weights_augmented.dot(position)  # type: ignore[union-attr]  # Eq. 18, W p + q0
    if j_limit is not None:
        _clip(q, j_limit, plan.joint_upper, out=q)
    # The tuples are built with tuple.__new__ (what their generated __new__ does, without its frame).
    belief = _tuple_new(GaussianState, (x, p))
    window = u[m : m + plan.n_slots * m].reshape(plan.n_slots, m)
    return _tuple_new(SSHCState, (belief, window, None)), q


def _small_reduced_step(
    plan: FastPlan,
    x_prev: FloatArray,
    p_prev: FloatArray,
    old_commands: FloatArray,
    feedback: FloatArray,
    command: FloatArray,
) -> tuple[SSHCState, FloatArray]:
    """:func:`_reduced_step` for ``n <= SMALL_STATE_MAX``, where the fixed cost of each call is the cost.

    The same algebra with the upper factor ``S = U^T U`` and the left-sided solve ``U^{-T} [R' | nu]``
    on the C-ordered right-hand side ``[R' ; nu^T ; z^T]`` (which the innovation map fills in one
    product), then ``P+ = R' - Y^T Y`` (one syrk) and ``x+ = z - Y^T y``: in the interleaved benchmark
    this sequence of calls is the cheapest at these sizes. Every array it writes is allocated here.
    """
    m, n = plan.n_controls, plan.n_state
    # u = [old window, v_c[k], p'_f[k], x, 1]: u[m : m + L m] is the new window, and one product
    # with the plan's (2n, len(u)) matrix gives nu = z - F x and z = [T p'_f - T q0, new window].
    u = np.concatenate((old_commands, command, feedback, x_prev, _ONE), axis=None)
    # rhs rows 0..n-1: R' (overwritten by the solve), row n: nu, row n + 1: z.
    rhs = plan.rhs_template.copy()  # type: ignore[union-attr]
    plan.small_innovation_map.dot(u, out=rhs[n:].reshape(-1))  # type: ignore[union-attr]
    memo, key = plan.factor_memo, p_prev.tobytes()
    recent = memo.recent
    for found in recent:
        if found[0] == key:
            _, chol, post = found  # a recent step's P: the same S, factor and P+ (see FactorMemo)
            break
    else:
        found, post = None, None
        # S = F P F^T + Q + R' (see _predict for the two ways of forming F P F^T).
        s = plan.transition.dot(p_prev).dot(plan.transition_t)
        s += plan.q_plus_r
        # s.T is F-contiguous, so LAPACK factors it in place: S = U^T U.
        chol, info = dpotrf(s.T, 0, 0, 1)
        if info != 0:
            raise np.linalg.LinAlgError(
                f"innovation covariance S is not positive definite (dpotrf info={info})"
            )
    # In place: rhs[:n + 1].T = [R' | nu] becomes U^{-T} [R' | nu] = [Y | y], so rhs[:n] = Y^T
    # and rhs[n] = y, with Y^T Y = R' S^{-1} R' and Y^T y = R' S^{-1} nu.
    dtrsm(1.0, chol, rhs[: n + 1].T, 0, 0, 1, 0, 1)
    y_t = rhs[:n]
    if post is not None:
        p = post.copy()  # P+ depends on P only: the memo's, bit for bit (a copy: never shared)
    else:
        p = y_t.dot(y_t.T)  # BLAS syrk: one triangle computed and mirrored, so exactly symmetric
        np.subtract(plan.r_reduced, p, out=p)  # type: ignore[arg-type]  # P+ = R' - R' S^{-1} R'
        # Private to the memo (no returned array shares its memory); P+ is kept from the first
        # reuse on, so a step that computes its factor pays no copy.
        if found is None:
            memo.recent = ((key, chol, None), *recent[: FACTOR_MEMO_SIZE - 1])
        else:
            memo.recent = tuple((key, chol, p.copy()) if e is found else e for e in recent)
    x = y_t.dot(rhs[n])
    np.subtract(rhs[n + 1], x, out=x)  # x+ = z - R' S^{-1} nu
    lower, upper, j_lower, j_upper = plan.box_lower, plan.box_upper, plan.joint_lower, plan.joint_upper
    if lower is not None and upper is not None:
        head = x[:m]  # the dense step's projection onto the control box (P unchanged)
        _clip(head, lower, upper, out=head)
    position = plan.output.dot(x)  # Eq. 19
    if lower is not None and upper is not None:
        _clip(position, lower, upper, out=position)
    q = plan.linear_weights.dot(position)  # type: ignore[union-attr]  # Eq. 18, q0 + W p
    q += plan.linear_origin
    if j_lower is not None and j_upper is not None:
        _clip(q, j_lower, j_upper, out=q)
    # The tuples are built with tuple.__new__ (what their generated __new__ does, without its frame).
    belief = _tuple_new(GaussianState, (x, p))
    window = u[m : m + plan.n_slots * m].reshape(plan.n_slots, m)
    return _tuple_new(SSHCState, (belief, window, None)), q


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
