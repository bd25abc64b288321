"""An optional compiled SSHC step (numba), numerically equivalent to :func:`sshc.estimation.ekf.sshc_step`.

Install with ``pip install 'sshc[fast]'``. Nothing here is needed by the rest of the package: the
numba kernels are compiled on first use (not at import), and without numba the functions raise an
``ImportError`` that names the extra; :data:`NUMBA_AVAILABLE` says whether numba can be imported.

The algebra is that of :mod:`sshc.estimation.fast` written as explicit loops, with no inverse:

* With a :class:`~sshc.synergy.linear.LinearSynergy` whose ``W`` determines p
  (:func:`sshc.estimation.fast.feedback_as_position`), one compiled call does the whole step in
  the reduced form: the prediction as row/column gathers plus the integrator rows, ``S = F P F^T +
  Q + R' = L L^T`` (Cholesky written out), ``[Y | y] = L^{-1} [R' | z - F x]`` by a substitution
  that skips the known zeros of the block lower triangular ``Y``, ``P+ = R' - Y^T Y``
  (one triangle accumulated and mirrored, so exactly symmetric) and ``x+ = z - Y^T y``; then the box
  projection and the joint command (Eq. 18-19). Other linear maps take the full ``z``, H and R in
  the same single call (``P+ = P - W^T W`` with ``W = L^{-1} H P``).
* Any other map is evaluated in Python between two compiled calls (prediction; then update and
  output position): its analytic :meth:`~sshc.synergy.base.SynergyMap.jacobian` if it has one,
  else the same forward differences as the dense step.

Results agree with the dense reference to rounding (tested to 1e-9).

Like the numpy step (:class:`sshc.estimation.fast.FactorMemo`), the small reduced kernel keeps a
memo per params: when a step ends on a fixed point of the covariance recursion (``P+`` equal to
``P`` bit for bit), it stores ``P``, the factor ``U``, ``Y`` and ``P+``; a later step whose ``P``
matches works only ``y = U^{-T} nu`` and ``x+ = z - Y^T y``, with the same operations in the same
order as the full step (no fused multiply-add: ``fastmath`` is off), so the result is the same bit
for bit (tested). The kernel holds the GIL, so threads sharing a params object cannot interleave
inside it.

:func:`compiled_batched_step` steps a :class:`~sshc.estimation.batched.BatchedParams` stack. With a
linear map it is one compiled loop over the members, each running exactly the single-filter kernel,
so batched and single compiled results are identical bit for bit; other maps are evaluated once per
step on the whole batch (``evaluate_batch``) between compiled per-member calls.

Cost: at the paper's size a compiled step is a few microseconds, of which about half is the call
itself: one ``np.empty`` for a single output buffer (up to :data:`SCRATCH_IN_OUTPUT_MAX` its tail is
also the kernel's scratch: an allocation inside the kernel costs more than the arithmetic at this
size), one compiled call with seven arguments (all constants are packed in one array, passed as a
private writable copy: numba types a read-only argument on a slow path; the kernel holds the GIL,
whose release would cost more than the work), four views of the buffer and the two state tuples.
Up to that size the kernel is a right-looking Cholesky carried onto the right-hand side ``[nu |
R']`` in one scratch array (rank-one updates of contiguous rows); above it, the left-looking form
with its own scratch, which is the faster one there. The loops are plain (not blocked): their cost
grows faster with n than the numpy path's BLAS/LAPACK kernels, which win for large states.
"""

from __future__ import annotations

import functools
import importlib.util
import math
import weakref
from dataclasses import dataclass
from typing import Any

import numpy as np

from sshc._validate import FloatArray
from sshc.estimation.batched import BatchedParams, BatchedState, _batched_jacobian
from sshc.estimation.ekf import GaussianState, SSHCState
from sshc.estimation.fast import feedback_as_position
from sshc.estimation.model import SSHCParams
from sshc.synergy.base import forward_difference_jacobian
from sshc.synergy.linear import LinearSynergy

__all__ = ["NUMBA_AVAILABLE", "compiled_batched_step", "compiled_sshc_step", "factor_memo"]


def _numba_available() -> bool:
    try:
        return importlib.util.find_spec("numba") is not None
    except (ImportError, ValueError):  # ValueError: a None placeholder in sys.modules
        return False


#: True if numba can be found (the ``fast`` extra is installed); looked up, not imported.
NUMBA_AVAILABLE: bool = _numba_available()

#: Length of the header of :attr:`_CompiledPlan.floats`.
_HEADER = 8
#: Largest state size n whose single compiled step keeps its scratch ``(n, 2 n + 1)`` in the output
#: buffer (saving an allocation, which is a visible part of a step this small) instead of allocating it.
SCRATCH_IN_OUTPUT_MAX = 32
_tuple_new = tuple.__new__


@functools.cache
def _kernels() -> dict[str, Any]:
    """Compile-on-first-call kernels; imports numba only when a compiled step is first asked for."""
    try:
        import numba
    except ImportError as exc:  # pragma: no cover - exercised only without numba
        raise ImportError(
            "the compiled SSHC step needs numba; install it with: pip install 'sshc[fast]'"
        ) from exc
    njit = numba.njit(cache=False, fastmath=False, nogil=True, error_model="numpy")
    # The single step is a few microseconds: releasing and retaking the GIL would be a visible part.
    njit_gil = numba.njit(cache=False, fastmath=False, nogil=False, error_model="numpy")

    @njit
    def predict(x, p, m, n_slots, dt, shift, q_p, q_v, xo, out):
        n = m * (1 + n_slots)
        src = np.empty(n, dtype=np.int64)
        for b in range(1 + n_slots):
            blk = b + 1 if (shift and 1 <= b < n_slots) else b
            for i in range(m):
                src[b * m + i] = blk * m + i
        # rows = F P: the p rows are P[p] + dt P[v0], the others gathered rows of P.
        rows = np.empty((n, n))
        for i in range(n):
            if i < m:
                for j in range(n):
                    rows[i, j] = p[i, j] + dt * p[m + i, j]
            else:
                s = src[i]
                for j in range(n):
                    rows[i, j] = p[s, j]
        # out = rows F^T, the same on the columns.
        for i in range(n):
            for j in range(n):
                if j < m:
                    out[i, j] = rows[i, j] + dt * rows[i, m + j]
                else:
                    out[i, j] = rows[i, src[j]]
        for a in range(m):
            for c in range(m):
                out[a, c] += q_p[a, c]
        for b in range(n_slots):
            off = m * (1 + b)
            for a in range(m):
                for c in range(m):
                    out[off + a, off + c] += q_v[a, c]
        for i in range(n):
            xo[i] = x[i] + dt * x[m + i] if i < m else x[src[i]]

    @njit
    def update(x, p, innovation, jac, r_f, r_c, xo, po):
        n = x.shape[0]
        n_joints, m = jac.shape
        n_meas = innovation.shape[0]
        n_slots = (n_meas - n_joints) // m
        # b = [H P | z - h]: b[a, :n] = (H P)[a], b[a, n] = innovation[a]
        b = np.empty((n_meas, n + 1))
        for a in range(n_joints):
            for k in range(n):
                b[a, k] = 0.0
            for c in range(m):
                jac_ac = jac[a, c]
                for k in range(n):
                    b[a, k] += jac_ac * p[c, k]
        for a in range(n_meas - n_joints):
            for k in range(n):
                b[n_joints + a, k] = p[m + a, k]
        for a in range(n_meas):
            b[a, n] = innovation[a]
        # S = (H P) H^T + R, lower triangle only
        s = np.empty((n_meas, n_meas))
        for a in range(n_meas):
            for c in range(a + 1):
                if c < n_joints:
                    acc = 0.0
                    for d in range(m):
                        acc += b[a, d] * jac[c, d]
                    s[a, c] = acc
                else:
                    s[a, c] = b[a, m + c - n_joints]
        for a in range(n_joints):
            for c in range(a + 1):
                s[a, c] += r_f[a, c]
        for blk in range(n_slots):
            off = n_joints + blk * m
            for a in range(m):
                for c in range(a + 1):
                    s[off + a, off + c] += r_c[a, c]
        # Cholesky S = L L^T in the lower triangle, then forward substitution L Y = b in place.
        for j in range(n_meas):
            acc = s[j, j]
            for k in range(j):
                acc -= s[j, k] * s[j, k]
            if not acc > 0.0:
                return False
            d = np.sqrt(acc)
            s[j, j] = d
            for i in range(j + 1, n_meas):
                acc = s[i, j]
                for k in range(j):
                    acc -= s[i, k] * s[j, k]
                s[i, j] = acc / d
        for i in range(n_meas):
            b_i = b[i]
            for k in range(i):
                lik = s[i, k]
                b_k = b[k]
                for col in range(n + 1):
                    b_i[col] -= lik * b_k[col]
            d = s[i, i]
            for col in range(n + 1):
                b_i[col] /= d
        # x+ = x + W^T (L^{-1} nu) and A = P - W^T W (outer-product accumulation), then
        # P+ = (A + A^T) / 2 as in the dense reference.
        # Only the lower triangle of W^T W is accumulated (it is symmetric); P's two triangles are
        # averaged, which is what averaging (P - W^T W) with its transpose gives.
        work = np.zeros((n, n))
        for i in range(n):
            xo[i] = x[i]
        for a in range(n_meas):
            b_a = b[a]
            nu_a = b_a[n]
            for i in range(n):
                b_ai = b_a[i]
                xo[i] += b_ai * nu_a
                w_i = work[i]
                for j in range(i + 1):
                    w_i[j] += b_ai * b_a[j]
        for i in range(n):
            for j in range(i + 1):
                v = 0.5 * (p[i, j] + p[j, i]) - work[i, j]
                po[i, j] = v
                po[j, i] = v
        return True

    @njit
    def clip(v, lower, upper):
        for i in range(v.shape[0]):
            if v[i] < lower[i]:
                v[i] = lower[i]
            if v[i] > upper[i]:
                v[i] = upper[i]

    @njit
    def output_position(x, m, n_slots, dt, pos):
        for i in range(m):
            acc = 0.0
            for b in range(n_slots):
                acc += x[m * (1 + b) + i]
            pos[i] = x[i] + dt * acc

    @njit
    def innovation_of(x, g_p, feedback, old_commands, command, nu, commands):
        n_slots, m = old_commands.shape
        n_joints = g_p.shape[0]
        for a in range(n_joints):
            nu[a] = feedback[a] - g_p[a]
        for b in range(n_slots):
            for i in range(m):
                c = old_commands[b + 1, i] if b + 1 < n_slots else command[i]
                commands[b, i] = c
                nu[n_joints + b * m + i] = c - x[m * (1 + b) + i]

    @njit
    def linear_eval(origin, weights, p, q):
        n_joints, m = weights.shape
        for a in range(n_joints):
            acc = 0.0
            for c in range(m):
                acc += weights[a, c] * p[c]
            q[a] = origin[a] + acc

    @njit
    def reduced_step(x, p, old_commands, feedback, command, fc, xo, po, co, qo, a, memo):
        # The update with the feedback as a direct measurement of p (sshc.estimation.fast): H = I,
        # R' = blockdiag(R_y, R_c, ..., R_c), S = F P F^T + Q + R' = U^T U, [y | Y] = U^{-T} [nu | R']
        # (Y block lower triangular), P+ = R' - Y^T Y, x+ = z - Y^T y. Layout of fc: see _pack.
        dt = fc[0]
        m, n_joints, n_slots = int(fc[1]), int(fc[2]), int(fc[3])
        shift, use_box, use_limits = fc[4] != 0.0, fc[5] != 0.0, fc[6] != 0.0
        o_rc = _HEADER + 2 * m * m + n_joints * n_joints
        o_q0 = o_rc + m * m
        o_w = o_q0 + n_joints
        o_box = o_w + n_joints * m
        o_lim = o_box + 2 * m
        o_t = o_lim + 2 * n_joints
        o_tq0 = o_t + m * n_joints
        o_ry = o_tq0 + m
        o_sp = o_ry + m * m
        o_sv = o_sp + m * m
        n = m * (1 + n_slots)
        # a, the scratch (n, 2 n + 1): row i is [S[i, :n] (upper triangle, becoming U), nu_i (becoming
        # y_i), R'[i] (becoming Y[i]; only the columns of blocks up to i's own are ever used)].
        # z = [T p'_f - T q0, new window], written into xo (x+ = z - Y^T y is then formed in place);
        # the window is also the new command state.
        for b in range(n_slots):
            for i in range(m):
                c = old_commands[b + 1, i] if b + 1 < n_slots else command[i]
                co[b, i] = c
                xo[m + b * m + i] = c
        for i in range(m):
            acc = 0.0
            for j in range(n_joints):
                acc += fc[o_t + i * n_joints + j] * feedback[j]
            xo[i] = acc - fc[o_tq0 + i]
        # memo = [valid, P, U, Y, P+] of the last full step that ended on a fixed point (each n n,
        # row-major; there P+ = P), or empty (no memo). If this step's P is bit for bit that P,
        # then so are S, U, Y and P+, which depend on P and the constants only: the step then works
        # y = U^{-T} nu and x+ = z - Y^T y alone, with the same operations in the same order as the
        # full step, so the result is the same bit for bit (sshc.estimation.fast.FactorMemo says
        # when this happens).
        o_key, o_u, o_y, o_post = 1, 1 + n * n, 1 + 2 * n * n, 1 + 3 * n * n
        hit = False
        if memo.shape[0] > 0 and memo[0] == 1.0:
            hit = True
            for i in range(n):
                p_i = p[i]
                for j in range(n):
                    v, w = p_i[j], memo[o_key + i * n + j]
                    # equal and of the same sign (zeros included); a NaN never matches
                    if v != w or math.copysign(1.0, v) != math.copysign(1.0, w):
                        hit = False
                        break
                if not hit:
                    break
        # The upper triangle of F P F^T and nu = z - F x: F copies coordinate src(j) into j (for
        # "shift", src(j) = j + M on the velocity slots but the newest), except the p rows, which are
        # A = [I, dt I, 0, ...]; the same operations as (F P) F^T formed row by row.
        last = n - m if shift else m
        for i in range(m):
            p_i, p_v = p[i], p[m + i]
            a_i = a[i]
            if not hit:
                for j in range(i, m):
                    a_i[j] = (p_i[j] + dt * p_v[j]) + dt * (p_i[m + j] + dt * p_v[m + j])
                for j in range(m, last):
                    a_i[j] = p_i[j + m] + dt * p_v[j + m]
                for j in range(last, n):
                    a_i[j] = p_i[j] + dt * p_v[j]
            a_i[n] = xo[i] - (x[i] + dt * x[m + i])
        for i in range(m, n):
            src = i + m if i < last else i
            p_s = p[src]
            a_i = a[i]
            if not hit:
                for j in range(i, last):
                    a_i[j] = p_s[j + m]
                for j in range(max(i, last), n):
                    a_i[j] = p_s[j]
            a_i[n] = xo[i] - x[src]
        if hit:
            # y = U^{-T} nu as the full step's column n; then x+ = z - Y^T y and P+ from the memo.
            for j in range(n):
                y_j = a[j, n] * (1.0 / memo[o_u + j * n + j])
                a[j, n] = y_j
                for i in range(j + 1, n):
                    a[i, n] -= memo[o_u + j * n + i] * y_j
            for k in range(n):
                y_k = a[k, n]
                for r in range((k // m + 1) * m):
                    xo[r] -= memo[o_y + k * n + r] * y_k
            for i in range(n):
                po_i = po[i]
                for j in range(n):
                    po_i[j] = memo[o_post + i * n + j]
        else:
            # + Q + R' on the diagonal blocks; the right-hand side R' (zeros left of each block).
            for b in range(1 + n_slots):
                off = b * m
                o_s = o_sp if b == 0 else o_sv
                o_r = o_ry if b == 0 else o_rc
                for r in range(m):
                    a_r = a[off + r]
                    for c in range(n + 1, n + 1 + off):
                        a_r[c] = 0.0
                    for c in range(m):
                        a_r[n + 1 + off + c] = fc[o_r + r * m + c]
                    for c in range(r, m):
                        a_r[off + c] += fc[o_s + r * m + c]
            # Right-looking Cholesky S = U^T U, carried onto the right-hand side: after step j row j
            # is [U[j], y_j, Y[j]] and the later rows are updated by rank-one steps on contiguous
            # rows. Row j of Y is zero right of its own block, so only the columns up to it are touched.
            for j in range(n):
                a_j = a[j]
                d = a_j[j]
                if not d > 0.0:
                    return False
                d = np.sqrt(d)
                a_j[j] = d
                inv = 1.0 / d
                e = n + 1 + (j // m + 1) * m
                for k in range(j + 1, e):
                    a_j[k] *= inv
                for i in range(j + 1, n):
                    f = a_j[i]
                    a_i = a[i]
                    for k in range(i, e):
                        a_i[k] -= f * a_j[k]
            # P+ = R' - Y^T Y (lower triangle, then mirrored: exactly symmetric), x+ = z - Y^T y.
            for i in range(n):
                po_i = po[i]
                for c in range(i + 1):
                    po_i[c] = 0.0
            for b in range(1 + n_slots):
                off = b * m
                o_r = o_ry if b == 0 else o_rc
                for r in range(m):
                    for c in range(r + 1):
                        po[off + r, off + c] = fc[o_r + r * m + c]
            for k in range(n):
                a_k = a[k]
                y_k = a_k[n]
                for r in range((k // m + 1) * m):
                    f = a_k[n + 1 + r]
                    xo[r] -= f * y_k
                    po_r = po[r]
                    for c in range(r + 1):
                        po_r[c] -= f * a_k[n + 1 + c]
            for r in range(n):
                for c in range(r):
                    po[c, r] = po[r, c]
            # Kept only at a fixed point (P+ is P bit for bit), where the next step will hit: storing
            # 4 n^2 numbers every step would cost more than a miss saves (a recursion that settles
            # on a cycle of rounding instead of a point never hits; sshc.estimation.fast.FactorMemo).
            fixed = memo.shape[0] > 0
            for i in range(n):
                if not fixed:
                    break
                p_i, po_i = p[i], po[i]
                for j in range(n):
                    v, w = p_i[j], po_i[j]
                    if v != w or math.copysign(1.0, v) != math.copysign(1.0, w):
                        fixed = False
                        break
            if fixed:
                memo[0] = 0.0
                for i in range(n):
                    a_i, p_i, po_i = a[i], p[i], po[i]
                    for j in range(n):
                        memo[o_key + i * n + j] = p_i[j]
                        memo[o_u + i * n + j] = a_i[j] if j >= i else 0.0
                        memo[o_y + i * n + j] = a_i[n + 1 + j]
                        memo[o_post + i * n + j] = po_i[j]
                memo[0] = 1.0
        # The box projection of p, Eq. 19 (clipped) and Eq. 18 (clipped to the joint limits).
        o_hi = o_box + m
        if use_box:
            for i in range(m):
                v = xo[i]
                if v < fc[o_box + i]:
                    v = fc[o_box + i]
                if v > fc[o_hi + i]:
                    v = fc[o_hi + i]
                xo[i] = v
        pos = a[0]  # the scratch is no longer needed: its first row holds the output position
        for i in range(m):
            acc = 0.0
            for b in range(n_slots):
                acc += xo[m * (1 + b) + i]
            v = xo[i] + dt * acc
            if use_box:
                if v < fc[o_box + i]:
                    v = fc[o_box + i]
                if v > fc[o_hi + i]:
                    v = fc[o_hi + i]
            pos[i] = v
        for j in range(n_joints):
            acc = 0.0
            for c in range(m):
                acc += fc[o_w + j * m + c] * pos[c]
            v = fc[o_q0 + j] + acc
            if use_limits:
                if v < fc[o_lim + j]:
                    v = fc[o_lim + j]
                if v > fc[o_lim + n_joints + j]:
                    v = fc[o_lim + n_joints + j]
            qo[j] = v
        return True

    @njit
    def reduced_step_large(x, p, old_commands, feedback, command, fc, xo, po, co, qo, scratch_unused, memo):
        # reduced_step for n > SCRATCH_IN_OUTPUT_MAX, where this left-looking form (its own scratch,
        # dot-product Cholesky, forward substitution row by row) is the faster one.
        # The update with the feedback as a direct measurement of p (sshc.estimation.fast): H = I,
        # R' = blockdiag(R_y, R_c, ..., R_c), S = F P F^T + Q + R' = L L^T, Y = L^{-1} R' (block lower
        # triangular), P+ = R' - Y^T Y, x+ = z - Y^T L^{-1} (z - F x). Layout of fc: see _pack.
        dt = fc[0]
        m, n_joints, n_slots = int(fc[1]), int(fc[2]), int(fc[3])
        shift, use_box, use_limits = fc[4] != 0.0, fc[5] != 0.0, fc[6] != 0.0
        o_rc = _HEADER + 2 * m * m + n_joints * n_joints
        o_q0 = o_rc + m * m
        o_w = o_q0 + n_joints
        o_box = o_w + n_joints * m
        o_lim = o_box + 2 * m
        o_t = o_lim + 2 * n_joints
        o_tq0 = o_t + m * n_joints
        o_ry = o_tq0 + m
        o_sp = o_ry + m * m
        o_sv = o_sp + m * m
        n = m * (1 + n_slots)
        # One scratch allocation: z (n), S (n, n), B = [R' | nu] (n, n + 1), the lower triangle of
        # Y^T Y (n, n); and src and the end of each coordinate's block (ints).
        scratch = np.empty(n + 2 * n * n + n * (n + 1))
        z = scratch[:n]
        s = scratch[n : n + n * n].reshape((n, n))
        work = scratch[n + n * n : n + 2 * n * n].reshape((n, n))
        bm = scratch[n + 2 * n * n :].reshape((n, n + 1))
        index = np.empty(2 * n, dtype=np.int64)
        src = index[:n]
        bend = index[n:]
        for b in range(1 + n_slots):
            blk = b + 1 if (shift and 1 <= b < n_slots) else b
            for i in range(m):
                src[b * m + i] = blk * m + i
                bend[b * m + i] = (b + 1) * m
        # z = [T p'_f - T q0, new window]; the window is also the new command state.
        for b in range(n_slots):
            for i in range(m):
                c = old_commands[b + 1, i] if b + 1 < n_slots else command[i]
                co[b, i] = c
                z[m + b * m + i] = c
        for a in range(m):
            acc = 0.0
            for j in range(n_joints):
                acc += fc[o_t + a * n_joints + j] * feedback[j]
            z[a] = acc - fc[o_tq0 + a]
        # The lower triangle of F P F^T: F copies coordinate src[i] into i, except the p rows,
        # A = [I, dt I, 0, ...]; the same operations as (F P) F^T formed row by row.
        for i in range(m):
            p_i, p_v = p[i], p[m + i]
            for j in range(i + 1):
                s[i, j] = (p_i[j] + dt * p_v[j]) + dt * (p_i[m + j] + dt * p_v[m + j])
        for i in range(m, n):
            p_s = p[src[i]]
            s_i = s[i]
            for j in range(m):
                s_i[j] = p_s[j] + dt * p_s[m + j]
            for j in range(m, i + 1):
                s_i[j] = p_s[src[j]]
        # B = [R' | nu], nu = z - F x.
        for i in range(n):
            for j in range(bend[i]):
                bm[i, j] = 0.0
        for b in range(1 + n_slots):
            off = b * m
            o_s = o_sp if b == 0 else o_sv
            o_r = o_ry if b == 0 else o_rc
            for a in range(m):
                for c in range(m):
                    bm[off + a, off + c] = fc[o_r + a * m + c]
                for c in range(a + 1):
                    s[off + a, off + c] += fc[o_s + a * m + c]
        for i in range(m):
            bm[i, n] = z[i] - (x[i] + dt * x[m + i])
        for i in range(m, n):
            bm[i, n] = z[i] - x[src[i]]
        # Cholesky S = L L^T in the lower triangle of s.
        for j in range(n):
            s_j = s[j]
            acc = s_j[j]
            for k in range(j):
                acc -= s_j[k] * s_j[k]
            if not acc > 0.0:
                return False
            d = np.sqrt(acc)
            s_j[j] = d
            for i in range(j + 1, n):
                s_i = s[i]
                acc = s_i[j]
                for k in range(j):
                    acc -= s_i[k] * s_j[k]
                s_i[j] = acc / d
        # Forward substitution L [Y | y] = [R' | nu] in place. Column block c of R' is zero above
        # row c m, and so is that block of Y: row i only touches the columns of blocks <= its own.
        for i in range(n):
            b_i = bm[i]
            s_i = s[i]
            for k in range(i):
                lik = s_i[k]
                b_k = bm[k]
                for col in range(bend[k]):
                    b_i[col] -= lik * b_k[col]
                b_i[n] -= lik * b_k[n]
            inv = 1.0 / s_i[i]
            for col in range(bend[i]):
                b_i[col] *= inv
            b_i[n] *= inv
        # x+ = z - Y^T y and the lower triangle of Y^T Y (outer-product accumulation over rows).
        for i in range(n):
            xo[i] = z[i]
            for j in range(i + 1):
                work[i, j] = 0.0
        for k in range(n):
            b_k = bm[k]
            y_k = b_k[n]
            for a in range(bend[k]):
                b_ka = b_k[a]
                xo[a] -= b_ka * y_k
                w_a = work[a]
                for c in range(a + 1):
                    w_a[c] += b_ka * b_k[c]
        # P+ = R' - Y^T Y in both triangles (exactly symmetric); R' is zero off its blocks.
        for a in range(n):
            for c in range(a + 1):
                v = -work[a, c]
                po[a, c] = v
                po[c, a] = v
        for b in range(1 + n_slots):
            off = b * m
            o_r = o_ry if b == 0 else o_rc
            for a in range(m):
                for c in range(a + 1):
                    v = fc[o_r + a * m + c] - work[off + a, off + c]
                    po[off + a, off + c] = v
                    po[off + c, off + a] = v
        box = fc[o_box : o_box + 2 * m]
        if use_box:
            clip(xo[:m], box[:m], box[m:])
        pos = z[:m]  # z is no longer needed: reuse its head for the output position
        output_position(xo, m, n_slots, dt, pos)
        if use_box:
            clip(pos, box[:m], box[m:])
        weights = fc[o_w : o_w + n_joints * m].reshape((n_joints, m))
        linear_eval(fc[o_q0 : o_q0 + n_joints], weights, pos, qo)
        if use_limits:
            clip(qo, fc[o_lim : o_lim + n_joints], fc[o_lim + n_joints : o_lim + 2 * n_joints])
        return True

    @njit
    def joint_step(x, p, old_commands, feedback, command, fc, xo, po, co, qo, scratch, memo):
        # The update with the full z, H and R (maps whose W does not allow the reduction).
        dt = fc[0]
        m, n_joints, n_slots = int(fc[1]), int(fc[2]), int(fc[3])
        shift, use_box, use_limits = fc[4] != 0.0, fc[5] != 0.0, fc[6] != 0.0
        o = _HEADER
        q_p = fc[o : o + m * m].reshape((m, m))
        o += m * m
        q_v = fc[o : o + m * m].reshape((m, m))
        o += m * m
        r_f = fc[o : o + n_joints * n_joints].reshape((n_joints, n_joints))
        o += n_joints * n_joints
        r_c = fc[o : o + m * m].reshape((m, m))
        o += m * m
        origin = fc[o : o + n_joints]
        o += n_joints
        weights = fc[o : o + n_joints * m].reshape((n_joints, m))
        o += n_joints * m
        box = fc[o : o + 2 * m]
        o += 2 * m
        limits = fc[o : o + 2 * n_joints]
        n = m * (1 + n_slots)
        xp = np.empty(n)
        pp = np.empty((n, n))
        predict(x, p, m, n_slots, dt, shift, q_p, q_v, xp, pp)
        g_p = np.empty(n_joints)
        linear_eval(origin, weights, xp[:m], g_p)
        nu = np.empty(n_joints + n_slots * m)
        innovation_of(xp, g_p, feedback, old_commands, command, nu, co)
        if not update(xp, pp, nu, weights, r_f, r_c, xo, po):
            return False
        if use_box:
            clip(xo[:m], box[:m], box[m:])
        pos = np.empty(m)
        output_position(xo, m, n_slots, dt, pos)
        if use_box:
            clip(pos, box[:m], box[m:])
        linear_eval(origin, weights, pos, qo)
        if use_limits:
            clip(qo, limits[:n_joints], limits[n_joints:])
        return True

    @njit
    def linear_member(x, p, old_commands, feedback, command, fc, xo, po, co, qo, scratch, memo):
        args = (x, p, old_commands, feedback, command, fc, xo, po, co, qo, scratch, memo)
        if fc[7] != 0.0:
            if x.shape[0] > SCRATCH_IN_OUTPUT_MAX:
                return reduced_step_large(*args)
            return reduced_step(*args)
        return joint_step(*args)

    def make_single(step):
        @njit_gil
        def single(x, p, old_commands, feedback, command, fc, out, memo):
            # out = [x+ (n), P+ (n n), window (L M), joint command (N), scratch?]: one buffer, sliced
            # here. The kernel's scratch (n, 2 n + 1) is its tail if it has one, else allocated.
            m, n_joints, n_slots = int(fc[1]), int(fc[2]), int(fc[3])
            n = m * (1 + n_slots)
            a, b = n + n * n, n + n * n + n_slots * m
            c = b + n_joints
            xo = out[:n]
            po = out[n:a].reshape((n, n))
            co = out[a:b].reshape((n_slots, m))
            if out.shape[0] >= c + n * (2 * n + 1):
                scratch = out[c : c + n * (2 * n + 1)].reshape((n, 2 * n + 1))
            elif n <= SCRATCH_IN_OUTPUT_MAX:
                scratch = np.empty((n, 2 * n + 1))
            else:
                scratch = np.empty((0, 0))  # the kernels for larger n allocate their own
            return step(x, p, old_commands, feedback, command, fc, xo, po, co, out[b:c], scratch, memo)

        return single

    @njit
    def linear_batch(x, p, old_commands, feedback, command, fc, xo, po, co, qo):
        n = x.shape[1]
        # Shared by the members, one after the other (the kernels for larger n allocate their own).
        scratch = np.empty((n, 2 * n + 1)) if n <= SCRATCH_IN_OUTPUT_MAX else np.empty((0, 0))
        no_memo = np.empty(0)  # the members differ: a memo of one member's factor would never hit
        for k in range(x.shape[0]):
            if not linear_member(
                x[k],
                p[k],
                old_commands[k],
                feedback[k],
                command[k],
                fc[k],
                xo[k],
                po[k],
                co[k],
                qo[k],
                scratch,
                no_memo,
            ):
                return k
        return -1

    return {
        "predict": predict,
        "update": update,
        "clip": clip,
        "output_position": output_position,
        "innovation_of": innovation_of,
        "linear_eval": linear_eval,
        "reduced_step": reduced_step,
        "joint_step": joint_step,
        "reduced_single": make_single(reduced_step),
        "reduced_large_single": make_single(reduced_step_large),
        "joint_single": make_single(joint_step),
        "linear_batch": linear_batch,
    }


@dataclass(frozen=True)
class _CompiledPlan:
    """Per-params constants in the form the kernels take.

    ``floats`` packs everything a linear-map kernel reads into one array (one argument instead of
    twenty keeps the compiled call's dispatch cheap): the header ``[dt, M, N, L, shift, use_box,
    use_limits, reduced]``, then ``q_p, q_v, r_f, r_c, q0, W, box (2, M), joint limits (2, N)`` and,
    if ``reduced``, the reduced update's ``T, T q0, R_y, Q_p + R_y, Q_v + R_c``, all raveled (zeros
    where they do not apply, so that members of a batch share one layout).
    ``fast_call`` is, for a linear map, what the step's single compiled call needs, unpacked at once:
    the kernel, a writable copy of ``floats``, the offsets ``n, a, b, c`` of ``P+``, the window, the
    joint command and its end in the output buffer (``x+`` starts at 0), the buffer's size (``c``,
    or more when it also holds the kernel's scratch) and the shapes of ``P+`` and the window.
    """

    floats: FloatArray
    linear: bool
    reduced: bool
    adaptive: bool
    fast_call: tuple[Any, ...] | None
    q_p: FloatArray
    q_v: FloatArray
    r_f: FloatArray
    r_c: FloatArray
    box: FloatArray
    limits: FloatArray


def _pack(params: SSHCParams) -> _CompiledPlan:
    g = params.synergy
    m, n_joints, n_slots, n = params.n_controls, params.n_joints, params.n_slots, params.n_state
    linear = type(g) is LinearSynergy
    box = np.stack([g.control_box.lower, g.control_box.upper])
    limits = np.stack([g.joint_limits.lower, g.joint_limits.upper])
    origin = np.array(g.origin) if linear else np.zeros(n_joints)  # type: ignore[attr-defined]
    weights = np.array(g.weights) if linear else np.zeros((n_joints, m))  # type: ignore[attr-defined]
    reduction = feedback_as_position(weights, params.r_f) if linear else None
    if reduction is not None:
        t_map, r_y = reduction
        reduced_parts: tuple[FloatArray, ...] = (
            t_map,
            t_map @ origin,
            r_y,
            params.q_p + r_y,
            params.q_v + params.r_c,
        )
    else:
        reduced_parts = (np.zeros((m, n_joints)), np.zeros(m), *(np.zeros((m, m)),) * 3)
    flags = (params.transition == "shift", params.constrain_to_box, params.clip_output, reduction is not None)
    header = [float(params.dt), m, n_joints, n_slots, *(float(bool(f)) for f in flags)]
    assert len(header) == _HEADER
    parts = (params.q_p, params.q_v, params.r_f, params.r_c, origin, weights, box, limits, *reduced_parts)
    floats = np.concatenate([header, *(np.ravel(a) for a in parts)]).astype(np.float64)
    blocks = [
        np.ascontiguousarray(a, dtype=np.float64) for a in (params.q_p, params.q_v, params.r_f, params.r_c)
    ]
    for arr in (floats, box, limits, *blocks):
        arr.flags.writeable = False
    q_p, q_v, r_f, r_c = blocks
    a = n + n * n
    b = a + n_slots * m
    small = n <= SCRATCH_IN_OUTPUT_MAX
    name = "joint_single" if reduction is None else "reduced_single" if small else "reduced_large_single"
    kernel = _kernels()[name]
    # The kernels get a private writable copy of the constants: numba types a read-only array
    # argument on a slow path (a few microseconds per call when its caches are cold). It is never
    # written and never handed out. Up to SCRATCH_IN_OUTPUT_MAX the output buffer also holds the
    # kernel's scratch, which saves the kernel an allocation.
    c = b + n_joints
    size = c + n * (2 * n + 1) if reduction is not None and small else c
    # The memo of the small reduced kernel (the last full step's P and factor of S; see
    # reduced_step): written only by that kernel, which holds the GIL, so steps on one plan from
    # several threads cannot interleave inside it. The other kernels take an empty one.
    memo = np.zeros(1 + 4 * n * n) if reduction is not None and small else np.empty(0)
    fast_call = (kernel, floats.copy(), n, a, b, c, size, (n, n), (n_slots, m), memo)
    return _CompiledPlan(
        floats=floats,
        linear=linear,
        reduced=reduction is not None,
        adaptive=params.adaptive is not None,
        fast_call=fast_call if linear else None,
        q_p=q_p,
        q_v=q_v,
        r_f=r_f,
        r_c=r_c,
        box=box,
        limits=limits,
    )


_PLANS: dict[int, tuple[weakref.ref[SSHCParams], _CompiledPlan]] = {}
# id(params) -> (weak reference to params, *what compiled_sshc_step's single call needs), for params
# with a linear map and no adaptive noise: one dictionary lookup per step instead of the plan's.
_CALLS: dict[int, tuple[Any, ...]] = {}


def _plan(params: SSHCParams) -> _CompiledPlan:
    key = id(params)
    entry = _PLANS.get(key)
    if entry is not None and entry[0]() is params:
        return entry[1]
    plan = _pack(params)

    def forget(_ref: weakref.ref[SSHCParams], key: int = key) -> None:
        _PLANS.pop(key, None)
        _CALLS.pop(key, None)

    _PLANS[key] = (weakref.ref(params, forget), plan)
    return plan


def factor_memo(params: SSHCParams) -> FloatArray:
    """The memo of ``params``' single compiled step (see the module docstring), for inspection.

    Shape ``(1 + 4 n^2,)``: ``[valid, P, U, Y, P+]`` of the last step computed in full that ended
    on a fixed point of the covariance recursion (``P+`` equal to ``P`` bit for bit), for the
    kernel of a reduced linear map with ``n <= SCRATCH_IN_OUTPUT_MAX``; empty for every other case
    (those kernels keep no memo). Setting element 0 to 0 makes the next step compute in full.
    """
    call = _plan(params).fast_call
    return call[-1] if call is not None else np.empty(0)


def _not_positive_definite(where: str = "") -> np.linalg.LinAlgError:
    return np.linalg.LinAlgError(f"{where}innovation covariance S is not positive definite")


def _as_f64(a: FloatArray) -> FloatArray:
    return np.ascontiguousarray(a, dtype=np.float64)


def compiled_sshc_step(
    params: SSHCParams, state: SSHCState, feedback: FloatArray, command: FloatArray
) -> tuple[SSHCState, FloatArray]:
    """One SSHC step, compiled; same semantics and results (to rounding) as ``ekf.sshc_step``.

    Parameters
    ----------
    params : SSHCParams
        The model (``adaptive`` must be None).
    state : SSHCState
        State after step k-1: ``x`` ``(n,)``, ``P`` ``(n, n)``, window ``(L, M)``.
    feedback : ndarray, shape (N,)
        ``p'_f[k]``.
    command : ndarray, shape (M,)
        ``v_c[k]``.

    Returns
    -------
    (SSHCState, ndarray of shape (N,))
        The state after step k (new arrays; inputs untouched) and the joint command ``p'_c[k]``.

    Raises
    ------
    ImportError
        If numba is not installed.
    NotImplementedError
        If ``params.adaptive`` is set.
    numpy.linalg.LinAlgError
        If the innovation covariance is not numerically positive definite.
    """
    key = id(params)
    entry = _CALLS.get(key)
    if entry is None or entry[0]() is not params:
        plan = _plan(params)
        if plan.adaptive:
            raise NotImplementedError(
                "compiled_sshc_step: params.adaptive is not supported; use ekf.sshc_step"
            )
        if plan.fast_call is None:
            return _python_map_step(params, plan, state, feedback, command)
        entry = _CALLS[key] = (_PLANS[key][0], *plan.fast_call)  # dropped with the plan (see _plan)
    # A linear map: one compiled call writes x+, P+, the window and the joint command into one new
    # buffer (up to SCRATCH_IN_OUTPUT_MAX its tail is the kernel's scratch); the returned arrays are
    # disjoint views of it (no two share memory).
    _, single, floats, n, a, b, c, size, p_shape, c_shape, memo = entry
    belief = state.belief
    out = np.empty(size)
    if not single(belief.x, belief.P, state.commands, feedback, command, floats, out, memo):
        raise _not_positive_definite()
    new_belief = _tuple_new(GaussianState, (out[:n], out[n:a].reshape(p_shape)))
    return _tuple_new(SSHCState, (new_belief, out[a:b].reshape(c_shape), None)), out[b:c]


def _python_map_step(
    params: SSHCParams, plan: _CompiledPlan, state: SSHCState, feedback: FloatArray, command: FloatArray
) -> tuple[SSHCState, FloatArray]:
    """:func:`compiled_sshc_step` for a map evaluated in Python: two compiled calls around it."""
    belief = state.belief
    k = _kernels()
    x, p, old = belief.x, belief.P, state.commands
    n = x.shape[0]
    xo, po, co = np.empty(n), np.empty((n, n)), np.empty(old.shape)
    x, p, old, fb, cmd = (_as_f64(a) for a in (x, p, old, feedback, command))
    m, n_slots, dt = params.n_controls, params.n_slots, float(params.dt)
    shift = params.transition == "shift"
    xp, pp = np.empty(n), np.empty((n, n))
    k["predict"](x, p, m, n_slots, dt, shift, plan.q_p, plan.q_v, xp, pp)
    g = params.synergy
    g_p = _as_f64(g(xp[:m]))
    jac = g.jacobian(xp[:m])
    if jac is None:
        jac = forward_difference_jacobian(g, xp[:m], g_p, params.jacobian_step)
    nu = np.empty(params.n_measurement)
    k["innovation_of"](xp, g_p, fb, old, cmd, nu, co)
    if not k["update"](xp, pp, nu, _as_f64(jac), plan.r_f, plan.r_c, xo, po):
        raise _not_positive_definite()
    return SSHCState(GaussianState(xo, po), co), _output(k, params, plan, xo)


def _output(k: dict[str, Any], params: SSHCParams, plan: _CompiledPlan, xo: FloatArray) -> FloatArray:
    """Box projection of ``xo`` (in place) and the joint command, with a Python-level map."""
    m = params.n_controls
    if params.constrain_to_box:
        k["clip"](xo[:m], plan.box[0], plan.box[1])
    pos = np.empty(m)
    k["output_position"](xo, m, params.n_slots, float(params.dt), pos)
    if params.constrain_to_box:
        k["clip"](pos, plan.box[0], plan.box[1])
    q = np.asarray(params.synergy(pos), dtype=np.float64)
    return np.clip(q, plan.limits[0], plan.limits[1]) if params.clip_output else q


_BATCH_PLANS: dict[int, tuple[weakref.ref[BatchedParams], FloatArray]] = {}


def _batch_floats(bparams: BatchedParams) -> FloatArray:
    """Each member's :attr:`_CompiledPlan.floats` stacked, shape ``(B, K)``."""
    key = id(bparams)
    entry = _BATCH_PLANS.get(key)
    if entry is not None and entry[0]() is bparams:
        return entry[1]
    # Writable (a read-only argument costs numba a slow typing path per call); private, never written.
    floats = np.stack([_plan(p).floats for p in bparams.members])

    def forget(_ref: weakref.ref[BatchedParams], key: int = key) -> None:
        _BATCH_PLANS.pop(key, None)

    _BATCH_PLANS[key] = (weakref.ref(bparams, forget), floats)
    return floats


def compiled_batched_step(
    bparams: BatchedParams, bstate: BatchedState, feedback: FloatArray, command: FloatArray
) -> tuple[BatchedState, FloatArray]:
    """:func:`sshc.estimation.batched.batched_step`, compiled: a loop of the single compiled step.

    Parameters
    ----------
    bparams : BatchedParams
        The B filters (one shared map).
    bstate : BatchedState
        ``x`` ``(B, n)``, ``P`` ``(B, n, n)``, ``commands`` ``(B, L, M)``.
    feedback : ndarray, shape (B, N)
    command : ndarray, shape (B, M)

    Returns
    -------
    (BatchedState, ndarray of shape (B, N))
        New states and joint commands. For a linear map member ``b`` equals
        :func:`compiled_sshc_step` on it bit for bit (the same kernel runs on each member).

    Raises
    ------
    ImportError
        If numba is not installed.
    numpy.linalg.LinAlgError
        If an innovation covariance is not numerically positive definite.
    """
    k = _kernels()
    x, p, old, fb, cmd = (_as_f64(a) for a in (bstate.x, bstate.P, bstate.commands, feedback, command))
    b = x.shape[0]
    xo, po, co = np.empty_like(x), np.empty_like(p), np.empty_like(old)
    g = bparams.synergy
    if type(g) is LinearSynergy:
        qo = np.empty((b, bparams.n_joints))
        bad = k["linear_batch"](x, p, old, fb, cmd, _batch_floats(bparams), xo, po, co, qo)
        if bad >= 0:
            raise _not_positive_definite(f"member {bad}: ")
        return BatchedState(xo, po, co), qo
    first = bparams.members[0]
    m, n_slots, dt = first.n_controls, first.n_slots, float(first.dt)
    shift = first.transition == "shift"
    plans = [_plan(member) for member in bparams.members]
    xp, pp = np.empty_like(x), np.empty_like(p)
    for i, plan in enumerate(plans):
        k["predict"](x[i], p[i], m, n_slots, dt, shift, plan.q_p, plan.q_v, xp[i], pp[i])
    g_p = _as_f64(g.evaluate_batch(xp[:, :m]))
    jac = np.broadcast_to(_batched_jacobian(bparams, xp[:, :m], g_p), (b, bparams.n_joints, m))
    nu = np.empty(bparams.n_measurement)
    for i, plan in enumerate(plans):
        k["innovation_of"](xp[i], g_p[i], fb[i], old[i], cmd[i], nu, co[i])
        if not k["update"](xp[i], pp[i], nu, _as_f64(jac[i]), plan.r_f, plan.r_c, xo[i], po[i]):
            raise _not_positive_definite(f"member {i}: ")
    box, limits = plans[0].box, plans[0].limits
    if first.constrain_to_box:
        np.clip(xo[:, :m], box[0], box[1], out=xo[:, :m])
    pos = xo[:, :m] + dt * xo[:, m:].reshape(b, n_slots, m).sum(axis=1)
    if first.constrain_to_box:
        pos = np.clip(pos, box[0], box[1])
    q = _as_f64(g.evaluate_batch(pos))
    if first.clip_output:
        q = np.clip(q, limits[0], limits[1])
    return BatchedState(xo, po, co), q
