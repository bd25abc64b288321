"""B independent SSHCs of the same shape, stepped together along a leading batch axis.

Each batch member ``b`` is exactly the filter of one :class:`~sshc.estimation.model.SSHCParams`
(its own ``Q_p``, ``Q_v``, ``R_f``, ``R_c``, its own state and inputs). What the members must share
is everything that fixes the array shapes and the model structure: ``M``, ``N``, ``d_f``, ``d_c``,
``transition``, ``dt``, ``jacobian_step``, ``clip_output`` and **one synergy map object** ``G``.

Design choice: one shared map, not per-member maps. ``G`` is evaluated once per step on the whole
batch through :meth:`~sshc.synergy.base.SynergyMap.evaluate_batch` ``(B, M) -> (B, N)``. Its Jacobian
is the constant ``W`` for a :class:`~sshc.synergy.linear.LinearSynergy` (used once for the whole
batch), the map's analytic :meth:`~sshc.synergy.base.SynergyMap.jacobian` called per member
otherwise, and if the map has none, forward differences with M more batched evaluations. Members
with different maps belong in different :class:`BatchedParams`.

The algebra is that of :mod:`sshc.estimation.fast` (block-gather prediction, ``H = blockdiag(J, I)``,
factored covariance update ``P+ = P - W^T W`` with ``W = L^{-1} H P``, ``S = L L^T``), written for
stacked arrays: numpy batched ``matmul``, :func:`numpy.linalg.cholesky` and a triangular solve on the
stacked Cholesky factors (scipy's ``solve_triangular`` does not broadcast over a batch axis). The
solve is either :func:`numpy.linalg.solve` on the factors (LAPACK LU per member; cheapest for a few
small members) or forward substitution written with batched numpy operations, one row per Python
iteration (m iterations whatever B; cheapest for large B or m). ``"auto"`` picks by size; both give
the same results to rounding.

Shared covariances: with a linear map and fixed ``Q`` the covariance recursion does not depend on
the data, so members with identical ``Q``, ``R`` and covariance can carry one covariance between
them (:mod:`sshc.estimation.batched_groups`; :func:`batched_initial_state` groups them by default).
A step then updates one covariance per group and its gain ``K^T = L^{-T} W``, and per member only
the mean: ``x += K (z - h)``, one matrix product for all of a group's members. Adaptive process
noise (:mod:`sshc.estimation.batched_adaptive`) is supported with one covariance per member.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Literal, NamedTuple

import numpy as np
from numpy.typing import ArrayLike

from sshc._validate import FloatArray
from sshc.estimation.adaptive import AdaptiveProcessNoise
from sshc.estimation.batched_adaptive import (
    AdaptivePlan,
    adaptive_plan,
    batched_next_monitor,
    batched_noise_scale,
)
from sshc.estimation.batched_groups import CovarianceGroups, covariance_sharable, share_covariances
from sshc.estimation.ekf import GaussianState, SSHCState
from sshc.estimation.fast import (
    IndexArray,
    block_diagonal_flat_indices,
    block_diagonal_values,
    transition_source,
)
from sshc.estimation.model import SSHCParams, Transition
from sshc.synergy.base import SynergyMap
from sshc.synergy.linear import LinearSynergy

__all__ = [
    "Backend",
    "BatchedParams",
    "BatchedState",
    "TriangularSolve",
    "batched_initial_state",
    "batched_output_position",
    "batched_step",
    "stack_states",
    "unstack_state",
]

TriangularSolve = Literal["auto", "lapack", "substitution"]
Backend = Literal["numpy", "numba"]


@dataclass(frozen=True)
class BatchedParams:
    """A stack of B :class:`SSHCParams` that share shapes, structure and the synergy map.

    Parameters
    ----------
    members : sequence of SSHCParams
        The B filters, B >= 1. They must agree on ``synergy`` (the same object), ``dt``, ``d_f``,
        ``d_c``, ``transition``, ``jacobian_step``, ``clip_output``, ``constrain_to_box`` and
        ``adaptive``; ``q_p``, ``q_v``, ``r_f`` and ``r_c`` may differ.

    Attributes
    ----------
    members : tuple of SSHCParams
        As given.
    q_value : ndarray, shape (B, M^2 (1 + L))
        Each member's ``Q`` diagonal blocks, in the order of ``q_index``.
    r_value : ndarray, shape (B, N^2 + L M^2)
        Each member's ``R`` diagonal blocks, in the order of ``r_index``.
    q_index, r_index, source, source_2d : ndarray of intp
        Shared flat indices (see :class:`sshc.estimation.fast.FastPlan`).
    adaptive_plan : AdaptivePlan or None
        Per-member constants of the adaptive process noise, if the members have it.

    Raises
    ------
    ValueError
        If the sequence is empty, holds something other than SSHCParams, or the members disagree
        on a shared field.
    """

    members: tuple[SSHCParams, ...]
    q_value: FloatArray = field(init=False, repr=False, compare=False)
    r_value: FloatArray = field(init=False, repr=False, compare=False)
    q_index: IndexArray = field(init=False, repr=False, compare=False)
    r_index: IndexArray = field(init=False, repr=False, compare=False)
    source: IndexArray = field(init=False, repr=False, compare=False)
    source_2d: IndexArray = field(init=False, repr=False, compare=False)
    adaptive_plan: AdaptivePlan | None = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        members = tuple(self.members)
        if not members:
            raise ValueError("members: needs at least one SSHCParams")
        for i, member in enumerate(members):
            if not isinstance(member, SSHCParams):
                raise ValueError(f"members[{i}]: expected SSHCParams, got {type(member).__name__}")
        first = members[0]
        for i, member in enumerate(members[1:], start=1):
            if member.synergy is not first.synergy:
                raise ValueError(f"members[{i}]: synergy must be the same object as members[0].synergy")
            for name in (
                "dt",
                "d_f",
                "d_c",
                "transition",
                "jacobian_step",
                "clip_output",
                "constrain_to_box",
            ):
                if getattr(member, name) != getattr(first, name):
                    raise ValueError(
                        f"members[{i}]: {name}={getattr(member, name)!r} differs from "
                        f"members[0].{name}={getattr(first, name)!r}"
                    )
        m, n_joints, n_slots, n = first.n_controls, first.n_joints, first.n_slots, first.n_state
        source = transition_source(m, n_slots, first.transition == "shift")
        derived = {
            "members": members,
            "q_value": np.stack([block_diagonal_values(p.q_p, p.q_v, n_slots) for p in members]),
            "r_value": np.stack([block_diagonal_values(p.r_f, p.r_c, n_slots) for p in members]),
            "q_index": block_diagonal_flat_indices(m, m, n_slots),
            "r_index": block_diagonal_flat_indices(n_joints, m, n_slots),
            "source": source,
            "source_2d": (source[:, None] * n + source[None, :]).ravel(),
            "adaptive_plan": adaptive_plan(members),
        }
        for name, value in derived.items():
            if isinstance(value, np.ndarray):
                value.flags.writeable = False
            object.__setattr__(self, name, value)

    @property
    def size(self) -> int:
        """B, the number of filters."""
        return len(self.members)

    @property
    def synergy(self) -> SynergyMap:
        """The shared map G."""
        return self.members[0].synergy

    @property
    def adaptive(self) -> AdaptiveProcessNoise | None:
        """The shared adaptive process-noise settings, or None for a fixed ``Q``."""
        return self.members[0].adaptive

    @property
    def transition(self) -> Transition:
        """The shared transition model."""
        return self.members[0].transition

    @property
    def dt(self) -> float:
        """The shared sample interval."""
        return float(self.members[0].dt)

    @property
    def n_controls(self) -> int:
        """M."""
        return self.members[0].n_controls

    @property
    def n_joints(self) -> int:
        """N."""
        return self.members[0].n_joints

    @property
    def n_slots(self) -> int:
        """L."""
        return self.members[0].n_slots

    @property
    def n_state(self) -> int:
        """n = M (1 + L)."""
        return self.members[0].n_state

    @property
    def n_measurement(self) -> int:
        """m = N + M L."""
        return self.members[0].n_measurement


class BatchedState(NamedTuple):
    """The stacked :class:`SSHCState` of B filters.

    Attributes
    ----------
    x : ndarray, shape (B, n)
        Posterior means.
    P : ndarray, shape (B, n, n), or (G, n, n) with ``groups``
        Posterior covariances: one per member, or one per group of members that share it.
    commands : ndarray, shape (B, L, M)
        Command windows, oldest first.
    groups : CovarianceGroups or None
        Which members share which covariance (:mod:`sshc.estimation.batched_groups`); None: each
        member has its own, ``P[b]``.
    monitor : ndarray of shape (B, M), or None
        The adaptive noise's moving averages (see :class:`~sshc.estimation.ekf.SSHCState`); None
        reads as zeros.
    """

    x: FloatArray
    P: FloatArray
    commands: FloatArray
    groups: CovarianceGroups | None = None
    monitor: FloatArray | None = None


def stack_states(states: Sequence[SSHCState]) -> BatchedState:
    """Stack B single-filter states (copied) into a :class:`BatchedState`, one covariance per member."""
    if not states:
        raise ValueError("states: needs at least one SSHCState")
    monitor = None
    if any(s.monitor is not None for s in states):
        m = states[0].commands.shape[1]
        monitor = np.stack([np.zeros(m) if s.monitor is None else s.monitor for s in states])
    return BatchedState(
        np.stack([s.belief.x for s in states]).astype(np.float64, copy=False),
        np.stack([s.belief.P for s in states]).astype(np.float64, copy=False),
        np.stack([s.commands for s in states]).astype(np.float64, copy=False),
        None,
        None if monitor is None else monitor.astype(np.float64, copy=False),
    )


def unstack_state(bstate: BatchedState, index: int) -> SSHCState:
    """The state of batch member ``index`` as an :class:`SSHCState` of new arrays."""
    groups = bstate.groups
    p = bstate.P[index if groups is None else int(groups.index[index])]
    monitor = None if bstate.monitor is None else bstate.monitor[index].copy()
    return SSHCState(GaussianState(bstate.x[index].copy(), p.copy()), bstate.commands[index].copy(), monitor)


def batched_initial_state(
    bparams: BatchedParams,
    positions: ArrayLike,
    *,
    position_variance: float = 1e-4,
    velocity_variance: float = 1e-4,
    share: bool | None = None,
) -> BatchedState:
    """B states at rest: :func:`~sshc.estimation.ekf.initial_state` for each row of ``positions`` (B, M).

    ``share``: group members with identical ``Q`` and ``R`` under one covariance
    (:func:`~sshc.estimation.batched_groups.share_covariances`); None (default) does so whenever
    the model allows it, False never. The monitor of adaptive members starts at zeros.
    """
    b, m, n = bparams.size, bparams.n_controls, bparams.n_state
    pos = np.asarray(positions, dtype=np.float64)
    if pos.shape != (b, m):
        raise ValueError(f"positions: expected shape {(b, m)}, got {pos.shape}")
    x = np.zeros((b, n))
    x[:, :m] = pos
    diag = np.concatenate([np.full(m, position_variance), np.full(n - m, velocity_variance)])
    p = np.zeros((b, n, n))
    p[:, np.arange(n), np.arange(n)] = diag
    monitor = None if bparams.adaptive is None else np.zeros((b, m))
    state = BatchedState(x, p, np.zeros((b, bparams.n_slots, m)), None, monitor)
    if share is None:
        share = covariance_sharable(bparams)
    return share_covariances(bparams, state) if share else state


def _batched_jacobian(bparams: BatchedParams, p: FloatArray, g_p: FloatArray) -> FloatArray:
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


def _solve_lower(chol: FloatArray, rhs: FloatArray, method: TriangularSolve) -> FloatArray:
    """``chol^{-1} rhs`` for stacked lower-triangular ``chol`` ``(B, m, m)`` and ``rhs`` ``(B, m, k)``."""
    b, m = chol.shape[0], chol.shape[1]
    if method == "auto":
        # Measured crossover (one BLAS thread): numpy's per-member LAPACK call costs a few microseconds
        # of copying and dispatch, the substitution m numpy calls whatever B.
        method = "substitution" if b >= 16 or m >= 32 else "lapack"
    if method == "lapack":
        return np.linalg.solve(chol, rhs)
    if method != "substitution":
        raise ValueError(f"triangular_solve: must be 'auto', 'lapack' or 'substitution', got {method!r}")
    out = np.empty_like(rhs)
    np.divide(rhs[:, 0], chol[:, 0, 0, None], out=out[:, 0])
    for i in range(1, m):
        # Row i: (rhs_i - L[i, :i] out[:i]) / L[i, i], the order of LAPACK's forward substitution.
        acc = rhs[:, i] - (chol[:, i : i + 1, :i] @ out[:, :i])[:, 0]
        np.divide(acc, chol[:, i, i, None], out=out[:, i])
    return out


def _predict_covariance(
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


def _adaptive_scale(
    bparams: BatchedParams, plan: AdaptivePlan, x_prev: FloatArray, monitor: FloatArray
) -> FloatArray:
    """Each member's ``s_k`` from its monitor and ``dG/dp`` at its last posterior position."""
    p_last = x_prev[:, : bparams.n_controls]
    g = bparams.synergy
    constant = isinstance(g, LinearSynergy) and type(g).jacobian is LinearSynergy.jacobian
    g_last = p_last if constant else np.asarray(g.evaluate_batch(p_last), dtype=np.float64)
    return batched_noise_scale(plan, monitor, _batched_jacobian(bparams, p_last, g_last))


def batched_step(
    bparams: BatchedParams,
    bstate: BatchedState,
    feedback: FloatArray,
    command: FloatArray,
    *,
    triangular_solve: TriangularSolve = "auto",
    backend: Backend = "numpy",
) -> tuple[BatchedState, FloatArray]:
    """One SSHC step of every batch member, as :func:`sshc.estimation.ekf.sshc_step` on each.

    Parameters
    ----------
    bparams : BatchedParams
        The B filters' parameters.
    bstate : BatchedState
        The states after step k-1: ``x`` ``(B, n)``, ``P`` ``(B, n, n)`` (or one per group),
        ``commands`` ``(B, L, M)``, the groups and the monitor.
    feedback : ndarray, shape (B, N)
        Each member's joint feedback ``p'_f[k]``.
    command : ndarray, shape (B, M)
        Each member's command velocity ``v_c[k]``.
    triangular_solve : {"auto", "lapack", "substitution"}
        How ``L^{-1} [H P | z - h]`` is computed; see the module docstring (numpy backend only).
    backend : {"numpy", "numba"}
        ``"numba"`` runs :func:`sshc.estimation.compiled.compiled_batched_step` on states with one
        covariance per member (needs the optional ``fast`` extra; raises ImportError without it);
        states with shared covariances take the numpy path, whose per-member work is two BLAS calls
        per group. Both agree with the dense step to rounding.

    Returns
    -------
    (BatchedState, ndarray of shape (B, N))
        The states after step k (new arrays, the same groups; the inputs are not modified) and the
        joint commands.

    Raises
    ------
    ValueError
        If the state has groups but the model does not allow sharing, or the groups do not match
        ``bparams``.
    NotImplementedError
        For ``backend="numba"`` with adaptive process noise.
    numpy.linalg.LinAlgError
        If an innovation covariance is not numerically positive definite.
    """
    groups, plan = bstate.groups, bparams.adaptive_plan
    if backend == "numba":
        if plan is not None:
            raise NotImplementedError("batched_step: backend='numba' does not support adaptive process noise")
        if groups is None:
            from sshc.estimation.compiled import compiled_batched_step  # optional: imported when asked

            return compiled_batched_step(bparams, bstate, feedback, command)
    elif backend != "numpy":
        raise ValueError(f"backend: must be 'numpy' or 'numba', got {backend!r}")
    if groups is not None:
        if not covariance_sharable(bparams):
            raise ValueError(
                "bstate.groups: covariances can be shared only with a constant Jacobian and fixed Q"
            )
        groups.check(bparams)
        if bstate.P.shape[0] != groups.size:
            raise ValueError(f"bstate.P: expected {groups.size} group covariances, got {bstate.P.shape[0]}")
    b, m, n_joints = bparams.size, bparams.n_controls, bparams.n_joints
    n, n_meas, n_slots, dt = bparams.n_state, bparams.n_measurement, bparams.n_slots, bparams.dt
    src = bparams.source
    g = bparams.synergy

    commands = np.empty_like(bstate.commands)
    commands[:, :-1] = bstate.commands[:, 1:]
    commands[:, -1] = command

    x_prev = bstate.x
    monitor, scale = None, None
    if plan is not None:
        monitor = np.zeros((b, m)) if bstate.monitor is None else bstate.monitor
        scale = _adaptive_scale(bparams, plan, x_prev, monitor)
    x = x_prev.take(src, axis=1)
    x[:, :m] += dt * x_prev[:, m : 2 * m]
    per_member = groups is None
    q_value = bparams.q_value if groups is None else groups.q_value
    r_value = bparams.r_value if groups is None else groups.r_value
    p = _predict_covariance(bparams, bstate.P, q_value, scale)
    k = p.shape[0]  # B, or G with shared covariances

    # Measurement model: G on the whole batch, H = blockdiag(J, I).
    g_p = np.asarray(g.evaluate_batch(x[:, :m]), dtype=np.float64)
    jac = _batched_jacobian(bparams, x[:, :m], g_p)
    jac_t = np.swapaxes(jac, -1, -2)

    # rhs[:, :n] = P H^T and, per member, rhs[:, n] = z - h (see fast._update).
    rhs = np.empty((k, n + 1 if per_member else n, n_meas))
    rhs[:, :n, :n_joints] = p[:, :, :m] @ jac_t
    rhs[:, :n, n_joints:] = p[:, :, m:]
    nu = rhs[:, n] if per_member else np.empty((b, n_meas))
    np.subtract(feedback, g_p, out=nu[:, :n_joints])
    np.subtract(commands.reshape(b, n_slots * m), x[:, m:], out=nu[:, n_joints:])
    if plan is not None and monitor is not None:
        monitor = batched_next_monitor(plan, monitor, jac, nu[:, :n_joints])

    s = np.empty((k, n_meas, n_meas))
    s[:, :n_joints] = jac @ rhs[:, :m]
    s[:, n_joints:] = rhs[:, m:n]
    s.reshape(k, n_meas * n_meas)[:, bparams.r_index] += r_value

    chol = np.linalg.cholesky(s)  # reads the lower triangle, like the dense cho_factor(lower=True)
    sol = _solve_lower(chol, np.swapaxes(rhs, 1, 2), triangular_solve)  # L^{-1} [H P | z - h]
    w = sol[:, :, :n]
    x_post: FloatArray
    if groups is None:
        x_post = x + (np.swapaxes(w, 1, 2) @ sol[:, :, n:])[:, :, 0]
    else:
        # Per group the gain K^T = L^{-T} W = S^{-1} H P, then for all its members at once
        # x += (z - h) K^T: one matrix product per group.
        gain_t = np.linalg.solve(np.swapaxes(chol, 1, 2), w)
        if groups.size == 1:
            x_post = x + nu @ gain_t[0]
        else:
            x_post = x.copy()
            for i, rows in enumerate(groups.members):
                x_post[rows] += nu[rows] @ gain_t[i]
    post = np.swapaxes(w, 1, 2) @ w  # W^T W = K S K^T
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
    return BatchedState(x_post, out, commands, groups, monitor), q


def batched_output_position(bparams: BatchedParams, bstate: BatchedState) -> FloatArray:
    """Eq. 19 for every member, ``(B, M)``: :func:`~sshc.estimation.ekf.output_position` on each."""
    m, b = bparams.n_controls, bparams.size
    x = bstate.x
    position: FloatArray = x[:, :m] + bparams.dt * x[:, m:].reshape(b, bparams.n_slots, m).sum(axis=1)
    return bparams.synergy.control_box.clip(position) if bparams.members[0].constrain_to_box else position
