"""An optional compiled SSHC step (numba), numerically equivalent to :func:`sshc.estimation.ekf.sshc_step`.

Install with ``pip install 'sshc[fast]'``. Nothing here is needed by the rest of the package: the
numba kernels are compiled on first use (not at import), and without numba the functions raise an
``ImportError`` that names the extra; :data:`NUMBA_AVAILABLE` says whether numba can be imported.

The algebra is that of :mod:`sshc.estimation.fast` written as explicit loops: the prediction as
row/column gathers plus the integrator rows, ``H = blockdiag(J, I)`` without forming H, the factored
covariance update ``P+ = P - W^T W`` with ``W = L^{-1} H P`` and ``S = L L^T`` (Cholesky and forward
substitution written out; no inverse), and the posterior exactly symmetric (only one triangle of
``W^T W`` is accumulated). Results agree with the dense reference to rounding (tested to 1e-9).

* With a :class:`~sshc.synergy.linear.LinearSynergy` the whole step (G, its constant Jacobian and
  the joint command included) runs in one compiled call.
* Any other map is evaluated in Python between two compiled calls (prediction; then update and
  output position): its analytic :meth:`~sshc.synergy.base.SynergyMap.jacobian` if it has one,
  else the same forward differences as the dense step.

:func:`compiled_batched_step` steps a :class:`~sshc.estimation.batched.BatchedParams` stack. With a
linear map it is one compiled loop over the members, each running exactly the single-filter kernel,
so batched and single compiled results are identical bit for bit; other maps are evaluated once per
step on the whole batch (``evaluate_batch``) between compiled per-member calls.

Cost: at the paper's size the compiled step's compute is a few microseconds; what remains is the
call itself (argument unboxing for eleven arrays, four output allocations, the state tuples). At
n >= 50 the plain loops lose to the BLAS/LAPACK kernels of the numpy path, which should be used
there.
"""

from __future__ import annotations

import functools
import importlib.util
import weakref
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from sshc._validate import FloatArray
from sshc.estimation.batched import BatchedParams, BatchedState, _batched_jacobian
from sshc.estimation.ekf import GaussianState, SSHCState
from sshc.estimation.model import SSHCParams
from sshc.synergy.base import forward_difference_jacobian
from sshc.synergy.linear import LinearSynergy

__all__ = ["NUMBA_AVAILABLE", "compiled_batched_step", "compiled_sshc_step"]


def _numba_available() -> bool:
    try:
        return importlib.util.find_spec("numba") is not None
    except (ImportError, ValueError):  # ValueError: a None placeholder in sys.modules
        return False


#: True if numba can be found (the ``fast`` extra is installed); looked up, not imported.
NUMBA_AVAILABLE: bool = _numba_available()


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
    def linear_step(x, p, old_commands, feedback, command, fc, ic, xo, po, co, qo):
        # ic = [M, N, L, shift, use_box, use_limits]; fc = [dt, q_p, q_v, r_f, r_c, q0, W, box, limits]
        m, n_joints, n_slots = ic[0], ic[1], ic[2]
        shift, use_box, use_limits = ic[3] != 0, ic[4] != 0, ic[5] != 0
        dt = fc[0]
        o = 1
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
        box = fc[o : o + 2 * m].reshape((2, m))
        o += 2 * m
        limits = fc[o : o + 2 * n_joints].reshape((2, n_joints))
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
            clip(xo[:m], box[0], box[1])
        pos = np.empty(m)
        output_position(xo, m, n_slots, dt, pos)
        if use_box:
            clip(pos, box[0], box[1])
        linear_eval(origin, weights, pos, qo)
        if use_limits:
            clip(qo, limits[0], limits[1])
        return True

    @njit
    def linear_batch(x, p, old_commands, feedback, command, fc, ic, xo, po, co, qo):
        for k in range(x.shape[0]):
            if not linear_step(
                x[k], p[k], old_commands[k], feedback[k], command[k], fc[k], ic, xo[k], po[k], co[k], qo[k]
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
        "linear_step": linear_step,
        "linear_batch": linear_batch,
    }


@dataclass(frozen=True)
class _CompiledPlan:
    """Per-params constants in the form the kernels take.

    ``floats`` is ``[dt, q_p, q_v, r_f, r_c, q0, W, box (2, M), joint limits (2, N)]`` raveled (``q0``
    and ``W`` are zeros unless the map is linear) and ``ints`` is ``[M, N, L, shift, use_box,
    use_limits]``: two arguments instead of fourteen keep the compiled call's dispatch cheap.
    """

    floats: FloatArray
    ints: NDArray[np.int64]
    linear: bool
    q_p: FloatArray
    q_v: FloatArray
    r_f: FloatArray
    r_c: FloatArray
    box: FloatArray
    limits: FloatArray


def _pack(params: SSHCParams) -> _CompiledPlan:
    g = params.synergy
    m, n_joints = params.n_controls, params.n_joints
    linear = type(g) is LinearSynergy
    box = np.stack([g.control_box.lower, g.control_box.upper])
    limits = np.stack([g.joint_limits.lower, g.joint_limits.upper])
    origin = np.array(g.origin) if linear else np.zeros(n_joints)  # type: ignore[attr-defined]
    weights = np.array(g.weights) if linear else np.zeros((n_joints, m))  # type: ignore[attr-defined]
    parts = (params.q_p, params.q_v, params.r_f, params.r_c, origin, weights, box, limits)
    floats = np.concatenate([[float(params.dt)], *(np.ravel(a) for a in parts)]).astype(np.float64)
    flags = (params.transition == "shift", params.constrain_to_box, params.clip_output)
    ints = np.array([m, n_joints, params.n_slots, *(int(bool(f)) for f in flags)], dtype=np.int64)
    blocks = [
        np.ascontiguousarray(a, dtype=np.float64) for a in (params.q_p, params.q_v, params.r_f, params.r_c)
    ]
    for arr in (floats, ints, box, limits, *blocks):
        arr.flags.writeable = False
    q_p, q_v, r_f, r_c = blocks
    return _CompiledPlan(floats, ints, linear, q_p, q_v, r_f, r_c, box, limits)


_PLANS: dict[int, tuple[weakref.ref[SSHCParams], _CompiledPlan]] = {}


def _plan(params: SSHCParams) -> _CompiledPlan:
    key = id(params)
    entry = _PLANS.get(key)
    if entry is not None and entry[0]() is params:
        return entry[1]
    plan = _pack(params)

    def forget(_ref: weakref.ref[SSHCParams], key: int = key) -> None:
        _PLANS.pop(key, None)

    _PLANS[key] = (weakref.ref(params, forget), plan)
    return plan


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
    if getattr(params, "adaptive", None) is not None:
        raise NotImplementedError("compiled_sshc_step: params.adaptive is not supported; use ekf.sshc_step")
    k = _kernels()
    plan = _plan(params)
    x, p, old = state.belief.x, state.belief.P, state.commands
    n = x.shape[0]
    xo, po, co = np.empty(n), np.empty((n, n)), np.empty(old.shape)
    if plan.linear:
        qo = np.empty(params.n_joints)
        if not k["linear_step"](x, p, old, feedback, command, plan.floats, plan.ints, xo, po, co, qo):
            raise _not_positive_definite()
        return SSHCState(GaussianState(xo, po), co), qo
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
    floats = np.stack([_plan(p).floats for p in bparams.members])
    floats.flags.writeable = False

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
        ints = _plan(bparams.members[0]).ints
        bad = k["linear_batch"](x, p, old, fb, cmd, _batch_floats(bparams), ints, xo, po, co, qo)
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
