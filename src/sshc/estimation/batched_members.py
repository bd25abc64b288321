"""The per-member batched SSHC step: every member with its own covariance (and gain).

What :func:`sshc.estimation.batched.batched_step` runs for states without shared covariances: any
map (its Jacobian shared when constant, per member otherwise), and adaptive process noise. The
algebra is that of :mod:`sshc.estimation.fast` (block-gather prediction, ``H = blockdiag(J, I)``,
factored covariance update ``P+ = P - W^T W`` with ``W = L^{-1} H P``, ``S = L L^T``), written for
stacked arrays. The prediction and the triangular solve also serve the shared-covariance step
(:mod:`sshc.estimation.batched_shared`), on one covariance per group.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Literal

import numpy as np
from scipy.linalg.lapack import dpotrf, dtrtri

from sshc._validate import FloatArray
from sshc.estimation.batched_adaptive import AdaptivePlan, batched_next_monitor, batched_noise_scale
from sshc.synergy.linear import LinearSynergy

if TYPE_CHECKING:  # pragma: no cover - import cycle at run time
    from sshc.estimation.batched import BatchedParams

__all__ = ["TriangularSolve", "batched_jacobian", "member_step", "predict_covariance", "solve_lower"]

TriangularSolve = Literal["auto", "lapack", "substitution", "inverse"]


def _resolve(method: TriangularSolve, b: int, m: int) -> TriangularSolve:
    """``"auto"``: the triangular inverse for small batches, the substitution for large B or m."""
    if method == "auto":
        return "substitution" if b > 48 or m >= 32 else "inverse"
    return method


def _cholesky_inverse(s: FloatArray) -> FloatArray:
    """``L^{-1}`` ``(B, m, m)`` of each member's Cholesky factor ``S = L L^T`` (lower triangle of ``s``)."""
    inverse = np.empty_like(s)
    for i in range(s.shape[0]):
        # s[i].T is F-contiguous: LAPACK factors s[i]'s lower triangle as U^T U without a copy.
        u, info = dpotrf(s[i].T, lower=0, clean=1, overwrite_a=0)
        if info != 0:
            raise np.linalg.LinAlgError(
                f"innovation covariance S is not positive definite (dpotrf info={info})"
            )
        u_inv, info = dtrtri(u, lower=0, overwrite_c=1)
        if info != 0:
            raise np.linalg.LinAlgError(f"triangular inverse failed (dtrtri info={info})")
        inverse[i] = u_inv.T
    return inverse


def solve_lower(chol: FloatArray, rhs: FloatArray, method: TriangularSolve) -> FloatArray:
    """``chol^{-1} rhs`` for stacked lower-triangular ``chol`` ``(B, m, m)`` and ``rhs`` ``(B, m, k)``.

    ``"lapack"``: :func:`numpy.linalg.solve` (LU per member); ``"substitution"``: forward
    substitution with batched numpy operations, one row per Python iteration; ``"inverse"``: each
    member's triangular inverse (LAPACK ``dtrtri``) and one stacked product. ``"auto"`` picks the
    inverse for small batches and the substitution for large B or m (measured, one BLAS thread).
    """
    b, m = chol.shape[0], chol.shape[1]
    method = _resolve(method, b, m)
    if method == "lapack":
        return np.linalg.solve(chol, rhs)
    if method == "inverse":
        inverse = np.empty_like(chol)
        for i in range(b):
            # chol[i].T is F-contiguous and upper triangular: dtrtri inverts it without a copy.
            inv_t, info = dtrtri(chol[i].T, lower=0)
            if info != 0:
                raise np.linalg.LinAlgError(f"triangular inverse failed (dtrtri info={info})")
            inverse[i] = inv_t.T
        return inverse @ rhs
    if method != "substitution":
        raise ValueError(
            f"triangular_solve: must be 'auto', 'lapack', 'substitution' or 'inverse', got {method!r}"
        )
    out = np.empty_like(rhs)
    np.divide(rhs[:, 0], chol[:, 0, 0, None], out=out[:, 0])
    for i in range(1, m):
        # Row i: (rhs_i - L[i, :i] out[:i]) / L[i, i], the order of LAPACK's forward substitution.
        acc = rhs[:, i] - (chol[:, i : i + 1, :i] @ out[:, :i])[:, 0]
        np.divide(acc, chol[:, i, i, None], out=out[:, i])
    return out


def predict_covariance(
    bparams: BatchedParams, p_prev: FloatArray, q_value: FloatArray, scale: FloatArray | None
) -> FloatArray:
    """``F P F^T + Q_k`` for stacked covariances ``(K, n, n)``, as in fast._predict.

    ``P = S P S^T + C + C^T + Q`` with ``C`` nonzero only in the p rows; ``scale`` ``(K,)`` (adaptive
    noise) adds ``(s - 1) Q_p`` to the position block, as :func:`sshc.estimation.ekf.predict` does.
    """
    k, m, n, dt, src = p_prev.shape[0], bparams.n_controls, bparams.n_state, bparams.dt, bparams.source
    p = p_prev.reshape(k, n * n).take(bparams.source_2d, axis=1).reshape(k, n, n)
    c = p_prev[:, m : 2 * m].take(src, axis=2)
    c *= dt
    c[:, :, :m] += (0.5 * dt * dt) * p_prev[:, m : 2 * m, m : 2 * m]
    p[:, :m] += c
    p[:, :, :m] += c.transpose(0, 2, 1)
    p.reshape(k, n * n)[:, bparams.q_index] += q_value
    plan = bparams.adaptive_plan
    if scale is not None and plan is not None:
        p[:, :m, :m] += (scale - 1.0)[:, None, None] * plan.q_p
    return p


def batched_jacobian(bparams: BatchedParams, p: FloatArray, g_p: FloatArray) -> FloatArray:
    """``dG/dp`` at each row of ``p`` ``(B, M)``: ``(N, M)`` if shared by all members, else ``(B, N, M)``."""
    g = bparams.synergy
    if isinstance(g, LinearSynergy) and type(g).jacobian is LinearSynergy.jacobian:
        return g.weights  # constant, so one (N, M) matrix serves the whole batch
    first = g.jacobian(p[0])
    if first is not None:
        rest = [np.asarray(g.jacobian(row), dtype=np.float64) for row in p[1:]]
        return np.stack([np.asarray(first, dtype=np.float64), *rest])
    # Forward differences with the same steps as sshc.synergy.base.forward_difference_jacobian, but
    # one batched evaluation per control dimension.
    step = bparams.members[0].jacobian_step
    h = step * np.maximum(1.0, np.abs(p))
    jac = np.empty((p.shape[0], g_p.shape[1], p.shape[1]))
    for i in range(p.shape[1]):
        shifted = p.copy()
        shifted[:, i] += h[:, i]
        h_taken = shifted[:, i] - p[:, i]  # the step actually taken after rounding
        jac[:, :, i] = (np.asarray(g.evaluate_batch(shifted), dtype=np.float64) - g_p) / h_taken[:, None]
    return jac


def _adaptive_scale(
    bparams: BatchedParams, plan: AdaptivePlan, x_prev: FloatArray, monitor: FloatArray
) -> FloatArray:
    """Each member's ``s_k`` from its monitor and ``dG/dp`` at its last posterior position."""
    p_last = x_prev[:, : bparams.n_controls]
    g = bparams.synergy
    constant = isinstance(g, LinearSynergy) and type(g).jacobian is LinearSynergy.jacobian
    g_last = p_last if constant else np.asarray(g.evaluate_batch(p_last), dtype=np.float64)
    return batched_noise_scale(plan, monitor, batched_jacobian(bparams, p_last, g_last))


def member_step(
    bparams: BatchedParams,
    x_prev: FloatArray,
    p_prev: FloatArray,
    old_commands: FloatArray,
    monitor_prev: FloatArray | None,
    feedback: FloatArray,
    command: FloatArray,
    triangular_solve: TriangularSolve = "auto",
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray | None, FloatArray]:
    """One step of B members with covariances ``p_prev`` ``(B, n, n)``.

    Returns the new means ``(B, n)``, covariances ``(B, n, n)``, command windows ``(B, L, M)``,
    monitors ``(B, M)`` (None without adaptive noise) and joint commands ``(B, N)``.
    """
    plan = bparams.adaptive_plan
    b, m, n_joints = bparams.size, bparams.n_controls, bparams.n_joints
    n, n_meas, n_slots, dt = bparams.n_state, bparams.n_measurement, bparams.n_slots, bparams.dt
    src = bparams.source
    g = bparams.synergy

    commands = np.empty_like(old_commands)
    commands[:, :-1] = old_commands[:, 1:]
    commands[:, -1] = command

    monitor, scale = None, None
    if plan is not None:
        monitor = np.zeros((b, m)) if monitor_prev is None else monitor_prev
        scale = _adaptive_scale(bparams, plan, x_prev, monitor)
    x = x_prev.take(src, axis=1)
    x[:, :m] += dt * x_prev[:, m : 2 * m]
    p = predict_covariance(bparams, p_prev, bparams.q_value, scale)

    # Measurement model: G on the whole batch, H = blockdiag(J, I).
    g_p = np.asarray(g.evaluate_batch(x[:, :m]), dtype=np.float64)
    jac = batched_jacobian(bparams, x[:, :m], g_p)
    jac_t = np.swapaxes(jac, -1, -2)

    # rhs[:, :n] = P H^T, rhs[:, n] = z - h (see fast._update).
    rhs = np.empty((b, n + 1, n_meas))
    if jac.ndim == 2:  # one Jacobian for the batch: one 2-D product instead of B small ones
        rhs[:, :n, :n_joints] = (p[:, :, :m].reshape(b * n, m) @ jac_t).reshape(b, n, n_joints)
    else:
        rhs[:, :n, :n_joints] = p[:, :, :m] @ jac_t
    rhs[:, :n, n_joints:] = p[:, :, m:]
    nu = rhs[:, n]
    np.subtract(feedback, g_p, out=nu[:, :n_joints])
    np.subtract(commands.reshape(b, n_slots * m), x[:, m:], out=nu[:, n_joints:])
    if plan is not None and monitor is not None:
        monitor = batched_next_monitor(plan, monitor, jac, nu[:, :n_joints])

    s = np.empty((b, n_meas, n_meas))
    if jac.ndim == 2:
        s[:, :n_joints] = np.tensordot(jac, rhs[:, :m], axes=([1], [1])).transpose(1, 0, 2)
    else:
        s[:, :n_joints] = jac @ rhs[:, :m]
    s[:, n_joints:] = rhs[:, m:n]
    s.reshape(b, n_meas * n_meas)[:, bparams.r_index] += bparams.r_value

    rhs_t = np.swapaxes(rhs, 1, 2)
    sol: FloatArray
    if _resolve(triangular_solve, b, n_meas) == "inverse":
        # Per member S = U^T U (dpotrf reads s's lower triangle, like the dense cho_factor) and
        # L^{-1} = U^{-T}, in one loop; then one stacked product.
        sol = _cholesky_inverse(s) @ rhs_t  # L^{-1} [H P | z - h]
    else:
        chol = np.linalg.cholesky(s)  # reads the lower triangle, like the dense cho_factor(lower=True)
        sol = solve_lower(chol, rhs_t, triangular_solve)
    w = sol[:, :, :n]
    # [W^T W | W^T L^{-1}(z - h)] = [K S K^T | K (z - h)] in one stacked product.
    both = np.swapaxes(w, 1, 2) @ sol
    x_post = x + both[:, :, n]
    post = both[:, :, :n]
    np.subtract(p, post, out=post)
    out = post + np.swapaxes(post, 1, 2)
    out *= 0.5

    box = g.control_box
    if bparams.members[0].constrain_to_box:
        np.clip(x_post[:, :m], box.lower, box.upper, out=x_post[:, :m])
    # Eq. 18-19 on the batch, in the order of ekf.output_position / ekf.joint_command.
    position: FloatArray = x_post[:, :m] + dt * x_post[:, m:].reshape(b, n_slots, m).sum(axis=1)
    if bparams.members[0].constrain_to_box:
        position = box.clip(position)
    q: FloatArray = np.asarray(g.evaluate_batch(position), dtype=np.float64)
    if bparams.members[0].clip_output:
        q = g.joint_limits.clip(q)
    return x_post, out, commands, monitor, q
