"""The compiled reduced SSHC update (numba): the feedback as a direct measurement of p.

Part of the optional compiled step (:mod:`sshc.estimation.compiled`, which documents the algebra,
the packed constants ``fc`` and the factor memo). :func:`reduced_kernels` builds the two kernels of
a :class:`~sshc.synergy.linear.LinearSynergy` whose ``W`` determines p: ``reduced_step`` (up to
:data:`sshc.estimation.compiled_kernels.SCRATCH_IN_OUTPUT_MAX`: a right-looking Cholesky carried
onto the right-hand side in one scratch array, with the factor memo) and ``reduced_step_large``
(above it: the left-looking form with its own scratch). Nothing here imports numba: the caller
passes its ``njit`` decorator and the two helper kernels that these call.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np

__all__ = ["reduced_kernels"]


def reduced_kernels(
    njit: Callable[[Any], Any], clip: Any, linear_eval: Any, output_position: Any, header: int
) -> tuple[Any, Any]:
    """``(reduced_step, reduced_step_large)``, compiled on first call with ``njit``.

    Parameters
    ----------
    njit : callable
        numba's ``njit`` decorator with the package's options.
    clip, linear_eval, output_position : numba dispatchers
        Helper kernels of :func:`sshc.estimation.compiled_kernels.kernels`.
    header : int
        Length of the header of the packed constants ``fc``.
    """

    @njit
    def reduced_step(x, p, old_commands, feedback, command, fc, xo, po, co, qo, a, memo):
        # The update with the feedback as a direct measurement of p (sshc.estimation.fast): H = I,
        # R' = blockdiag(R_y, R_c, ..., R_c), S = F P F^T + Q + R' = U^T U, [y | Y] = U^{-T} [nu | R']
        # (Y block lower triangular), P+ = R' - Y^T Y, x+ = z - Y^T y. Layout of fc: see _pack.
        dt = fc[0]
        m, n_joints, n_slots = int(fc[1]), int(fc[2]), int(fc[3])
        shift, use_box, use_limits = fc[4] != 0.0, fc[5] != 0.0, fc[6] != 0.0
        o_rc = header + 2 * m * m + n_joints * n_joints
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
        o_rc = header + 2 * m * m + n_joints * n_joints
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

    return reduced_step, reduced_step_large
