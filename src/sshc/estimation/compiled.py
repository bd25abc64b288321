"""An optional compiled SSHC step (numba), numerically equivalent to :func:`sshc.estimation.ekf.sshc_step`.

Install with ``pip install 'sshc[fast]'``. Nothing here is needed by the rest of the package: the
numba kernels are compiled on first use (not at import), and without numba the functions raise an
``ImportError`` that names the extra; :data:`NUMBA_AVAILABLE` says whether numba can be imported.
This module holds the plans and the functions a user calls; the kernels are in
:mod:`sshc.estimation.compiled_kernels` and :mod:`sshc.estimation.compiled_reduced`.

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

The factor memo: like the numpy step (:class:`~sshc.estimation.fast.FactorMemo`), the small
reduced kernel keeps a memo per params: when a step ends on a fixed point of the covariance
recursion (``P+`` equal to ``P`` bit for bit), it stores ``P``, the factor ``U``, ``Y`` and ``P+``;
a later step whose ``P`` matches works only ``y = U^{-T} nu`` and ``x+ = z - Y^T y``, with the same
operations in the same order as the full step (no fused multiply-add: ``fastmath`` is off), so the
result is the same bit for bit (tested). The kernel holds the GIL, so threads sharing a params
object cannot interleave inside it.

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

import importlib.util
import weakref
from dataclasses import dataclass
from typing import Any

import numpy as np

from sshc._validate import FloatArray
from sshc.estimation.batched import BatchedParams, BatchedState, _batched_jacobian
from sshc.estimation.compiled_kernels import HEADER, SCRATCH_IN_OUTPUT_MAX, kernels
from sshc.estimation.ekf import GaussianState, SSHCState
from sshc.estimation.fast_plan import feedback_as_position
from sshc.estimation.model import SSHCParams
from sshc.synergy.base import forward_difference_jacobian
from sshc.synergy.linear import LinearSynergy

__all__ = [
    "NUMBA_AVAILABLE",
    "SCRATCH_IN_OUTPUT_MAX",
    "compiled_batched_step",
    "compiled_sshc_step",
    "factor_memo",
]


def _numba_available() -> bool:
    try:
        return importlib.util.find_spec("numba") is not None
    except (ImportError, ValueError):  # ValueError: a None placeholder in sys.modules
        return False


#: True if numba can be found (the ``fast`` extra is installed); looked up, not imported.
NUMBA_AVAILABLE: bool = _numba_available()

_tuple_new = tuple.__new__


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
    assert len(header) == HEADER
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
    kernel = kernels()[name]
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
    k = kernels()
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
    k = kernels()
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
