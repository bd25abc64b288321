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

Per-member covariances (:mod:`sshc.estimation.batched_members`): the algebra is that of
:mod:`sshc.estimation.fast` (block-gather prediction, ``H = blockdiag(J, I)``,
factored covariance update ``P+ = P - W^T W`` with ``W = L^{-1} H P``, ``S = L L^T``), written for
stacked arrays: numpy batched ``matmul`` (one 2-D product where the Jacobian is shared),
:func:`numpy.linalg.cholesky` and a triangular solve on the stacked Cholesky factors (scipy's
``solve_triangular`` does not broadcast over a batch axis): :func:`numpy.linalg.solve` on the factors
(LAPACK LU per member), each member's triangular inverse and one stacked product (cheapest for small
batches), or forward substitution written with batched numpy operations, one row per Python
iteration (m iterations whatever B; cheapest for large B or m). ``"auto"`` picks by size; all give
the same results to rounding.

Shared covariances: with a linear map and fixed ``Q`` the covariance recursion does not depend on
the data, so members with identical ``Q``, ``R`` and covariance can carry one covariance between
them (:mod:`sshc.estimation.batched_groups`; :func:`batched_initial_state` groups them by default).
A step (:mod:`sshc.estimation.batched_shared`) then updates one covariance and gain per group, and
per member only the mean, an affine map of the previous mean and the new measurement (a few matrix
products for all of a group's members). Adaptive process noise
(:mod:`sshc.estimation.batched_adaptive`) is supported with one covariance per member.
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
)
from sshc.estimation.batched_groups import CovarianceGroups, covariance_sharable, share_covariances
from sshc.estimation.batched_members import TriangularSolve, batched_jacobian, member_step
from sshc.estimation.batched_shared import shared_step
from sshc.estimation.ekf import GaussianState, SSHCState
from sshc.estimation.fast_plan import (
    IndexArray,
    block_diagonal_flat_indices,
    block_diagonal_values,
    transition_source,
)
from sshc.estimation.model import SSHCParams, Transition
from sshc.synergy.base import SynergyMap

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


_batched_jacobian = batched_jacobian  # the name sshc.estimation.compiled imports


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
    triangular_solve : {"auto", "lapack", "substitution", "inverse"}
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
        x, cov, cmds, q = shared_step(
            bparams, groups, bstate.x, bstate.P, bstate.commands, feedback, command, triangular_solve
        )
        return BatchedState(x, cov, cmds, groups, None), q
    x, cov, cmds, monitor, q = member_step(
        bparams, bstate.x, bstate.P, bstate.commands, bstate.monitor, feedback, command, triangular_solve
    )
    return BatchedState(x, cov, cmds, None, monitor), q


def batched_output_position(bparams: BatchedParams, bstate: BatchedState) -> FloatArray:
    """Eq. 19 for every member, ``(B, M)``: :func:`~sshc.estimation.ekf.output_position` on each."""
    m, b = bparams.n_controls, bparams.size
    x = bstate.x
    position: FloatArray = x[:, :m] + bparams.dt * x[:, m:].reshape(b, bparams.n_slots, m).sum(axis=1)
    return bparams.synergy.control_box.clip(position) if bparams.members[0].constrain_to_box else position
