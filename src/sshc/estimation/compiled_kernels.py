"""The numba kernels of the optional compiled SSHC step (:mod:`sshc.estimation.compiled`).

:func:`kernels` imports numba and defines the kernels on first call (never at import): the helpers
(prediction, update, clipping, output position, innovation, linear map), the update with the full
``z``, H and R for linear maps that do not allow the reduction, the reduced kernels of
:mod:`sshc.estimation.compiled_reduced`, the single-step entry points (one output buffer, sliced
inside the compiled code) and the batch loop. The algebra and the layout of the packed constants
``fc`` are documented in :mod:`sshc.estimation.compiled`.
"""

from __future__ import annotations

import functools
from typing import Any

import numpy as np

from sshc.estimation.compiled_reduced import reduced_kernels

__all__ = ["HEADER", "SCRATCH_IN_OUTPUT_MAX", "kernels"]

#: Length of the header of the packed constants (``_CompiledPlan.floats`` in sshc.estimation.compiled).
HEADER = 8
#: Largest state size n whose single compiled step keeps its scratch ``(n, 2 n + 1)`` in the output
#: buffer (saving an allocation, which is a visible part of a step this small) instead of allocating it.
SCRATCH_IN_OUTPUT_MAX = 32


@functools.cache
def kernels() -> dict[str, Any]:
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

    reduced_step, reduced_step_large = reduced_kernels(njit, clip, linear_eval, output_position, HEADER)

    @njit
    def joint_step(x, p, old_commands, feedback, command, fc, xo, po, co, qo, scratch, memo):
        # The update with the full z, H and R (maps whose W does not allow the reduction).
        dt = fc[0]
        m, n_joints, n_slots = int(fc[1]), int(fc[2]), int(fc[3])
        shift, use_box, use_limits = fc[4] != 0.0, fc[5] != 0.0, fc[6] != 0.0
        o = HEADER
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
        # No factor memo here: one per member would need per-member storage, and this loop releases
        # the GIL, so two threads stepping one batch could interleave inside a member's memo.
        no_memo = np.empty(0)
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
