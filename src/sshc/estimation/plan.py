"""The constants of a batch of SSHC filters, derived once: the plan every kernel steps over.

A :class:`FilterPlan` holds what does not change from step to step for K parameter sets
(:class:`~sshc.estimation.model.SSHCParams`) that share one synergy map and one model structure
(``M``, ``N``, ``d_f``, ``d_c``, ``dt``, transition, box and output clipping) and may differ in
their noise (``Q_p``, ``Q_v``, ``R_f``, ``R_c``). Which member of a batch uses which parameter set
is part of the state's layout (:mod:`sshc.estimation.layout`).

The plan asks the map what it can do: when :meth:`~sshc.synergy.base.SynergyMap.affine` gives
``G(p) = q0 + W p``, the Jacobian is the constant ``W`` and, when ``W`` determines ``p``, the
joint feedback can be turned into a direct measurement of ``p`` (:func:`feedback_as_position`),
which the structured kernel uses. This module is constants only; the arithmetic is in
:mod:`sshc.estimation.kernels`.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import NDArray
from scipy.linalg import cho_factor, cho_solve

from sshc._validate import BoolArray, FloatArray
from sshc.estimation.model import SSHCParams
from sshc.synergy.base import Box, SynergyMap

__all__ = [
    "REDUCED_MAX_CONDITION",
    "REDUCED_MAX_VARIANCE",
    "FeedbackReduction",
    "FilterPlan",
    "IndexArray",
    "feedback_as_position",
    "filter_plan",
]

IndexArray = NDArray[np.intp]

#: Largest condition number of ``W^T R_f^-1 W`` for which the feedback is reduced to a measurement of p.
REDUCED_MAX_CONDITION = 1e8
#: Largest entry of ``R_y`` (the reduced measurement's covariance) for which the reduction is used:
#: beyond it the feedback hardly determines p and the full update is the accurate one.
REDUCED_MAX_VARIANCE = 1e4


def feedback_as_position(
    weights: FloatArray,
    r_f: FloatArray,
    max_condition: float = REDUCED_MAX_CONDITION,
    max_variance: float = REDUCED_MAX_VARIANCE,
) -> tuple[FloatArray, FloatArray] | None:
    """``(T, R_y)`` of the feedback's generalised-least-squares estimate of p, or None.

    For ``q = q0 + W p + e``, ``e ~ N(0, R_f)``: ``R_y = (W^T R_f^{-1} W)^{-1}`` ``(M, M)`` and
    ``T = R_y W^T R_f^{-1}`` ``(M, N)``, with Cholesky solves. None if ``W`` ``(N, M)`` has fewer
    rows than columns, ``W^T R_f^{-1} W`` is not positive definite with a condition number of at
    most ``max_condition``, or an entry of ``R_y`` exceeds ``max_variance``.
    """
    n_joints, m = weights.shape
    if n_joints < m:
        return None
    rf_weights = cho_solve(cho_factor(r_f, lower=True), weights)  # R_f^{-1} W
    info = weights.T @ rf_weights
    info = 0.5 * (info + info.T)
    eig = np.linalg.eigvalsh(info)
    if not (np.all(np.isfinite(eig)) and eig[0] > 0.0 and eig[-1] <= max_condition * eig[0]):
        return None
    factor = cho_factor(info, lower=True)
    r_y = cho_solve(factor, np.eye(m))
    r_y = 0.5 * (r_y + r_y.T)
    if not np.max(np.abs(r_y)) <= max_variance:
        return None
    return cho_solve(factor, rf_weights.T), r_y


class FeedbackReduction(NamedTuple):
    """The feedback of one parameter set, joint mask and noise scaling as a measurement of p.

    ``y = T p'_f - offset`` ``(M,)`` measures p with covariance ``r_y``; ``r_state`` is
    ``blockdiag(R_y, R_c, ..., R_c)`` ``(n, n)``, the covariance of ``[y, command window]``.
    ``screen`` ``(M + N, N)`` stacks ``T`` above ``C``, where ``|C (p'_f - q0)|^2`` is the part of
    the feedback's normalised innovation that no p explains (the least-squares residual), and
    ``residual_offset`` ``(N,)`` is ``C q0``.
    """

    t_map: FloatArray
    offset: FloatArray
    r_y: FloatArray
    r_state: FloatArray
    screen: FloatArray
    residual_offset: FloatArray
    #: ``offset`` above ``residual_offset``, ``(M + N,)``: what ``screen @ p'_f`` is reduced by.
    screen_offset: FloatArray


@dataclass(frozen=True, eq=False)
class FilterPlan:
    """Constants of K parameter sets with one map and one structure.

    Attributes
    ----------
    params : tuple of SSHCParams
        The K parameter sets; index ``k`` is what a layout's ``group_param`` refers to.
    synergy : SynergyMap
        The shared map G.
    n_controls, n_joints, n_slots, n_state, n_meas : int
        ``M``, ``N``, ``L``, ``n = M (1 + L)``, ``m = N + M L``.
    dt : float
    transition, transition_t : ndarray, shape (n, n)
        ``F`` and ``F^T``.
    q, q_p, r, r_f : ndarray, shapes (K, n, n), (K, M, M), (K, m, m), (K, N, N)
    output : ndarray, shape (M, n)
        Eq. 19 as a matrix: ``p[k+d_c+1] = output @ x``.
    box : tuple of two (M,) arrays, or None
        The control box when the params constrain the estimate to it.
    limits : tuple of two (N,) arrays, or None
        The joint limits when the params clip the output to them.
    affine : tuple ``(q0 (N,), W (N, M))`` or None
        What the map says of itself (:meth:`~sshc.synergy.base.SynergyMap.affine`).
    control_box : Box
        The map's control box, asked once.
    r_f_diagonal : ndarray, shape (K, N), or None
        The diagonals of ``r_f`` when every parameter set's feedback noise is uncorrelated
        (then ``R_f^-1`` is a division), else None.
    memo : dict
        The structured kernel's factor memo (mutable, like the linearisations of
        :meth:`linearise`; neither ever changes a result).
    """

    params: tuple[SSHCParams, ...]
    synergy: SynergyMap
    n_controls: int
    n_joints: int
    n_slots: int
    n_state: int
    n_meas: int
    dt: float
    transition: FloatArray
    transition_t: FloatArray
    q: FloatArray
    q_p: FloatArray
    r: FloatArray
    r_f: FloatArray
    output: FloatArray
    box: tuple[FloatArray, FloatArray] | None
    limits: tuple[FloatArray, FloatArray] | None
    affine: tuple[FloatArray, FloatArray] | None
    control_box: Box
    r_f_diagonal: FloatArray | None = None
    memo: dict[Any, Any] = field(default_factory=dict, repr=False)
    # Reductions by parameter set (every joint, no scaling) or by (set, mask, scaling).
    _reductions: dict[Any, FeedbackReduction | None] = field(default_factory=dict, repr=False)
    # The map's last few linearisations, by the bytes of the positions.
    _linearised: dict[bytes, tuple[FloatArray, FloatArray]] = field(default_factory=dict, repr=False)

    @property
    def size(self) -> int:
        """K, the number of parameter sets."""
        return len(self.params)

    def linearise(self, p: FloatArray) -> tuple[FloatArray, FloatArray]:
        """``G`` ``(B, N)`` and ``dG/dp`` ``(B, N, M)`` at positions ``p`` ``(B, M)`` (read-only).

        The map's :meth:`~sshc.synergy.base.SynergyMap.linearise_batch`, remembered for the last
        few positions: a step asks for the same positions more than once (the restarts' evidence
        and the prediction at rest), and a map such as the ROC tables costs tens of microseconds.
        Entries that are not finite are returned as the map gave them.
        """
        key = p.tobytes()
        hit = self._linearised.get(key)
        if hit is not None and hit[0].shape[0] == p.shape[0]:
            return hit
        with np.errstate(all="ignore"):
            value, jac = self.synergy.linearise_batch(p)
        value = np.array(value, dtype=np.float64)
        jac = np.array(jac, dtype=np.float64)
        value.flags.writeable = False
        jac.flags.writeable = False
        if len(self._linearised) >= 4:
            self._linearised.pop(next(iter(self._linearised)))
        self._linearised[key] = (value, jac)
        return value, jac

    def reduction(
        self, k: int, valid: BoolArray | None = None, r_scale: FloatArray | None = None
    ) -> FeedbackReduction | None:
        """The :class:`FeedbackReduction` of parameter set ``k`` with the joints of ``valid`` ``(N,)``
        and the feedback noise sd scaled by ``r_scale`` ``(N,)``; None if the map is not affine or
        the feedback so masked does not determine p. Memoised per distinct mask and scaling."""
        if self.affine is None:
            return None
        if valid is None and r_scale is None and k in self._reductions:
            return self._reductions[k]  # every joint, no scaling: the common case
        key = (k, None if valid is None else valid.tobytes(), None if r_scale is None else r_scale.tobytes())
        if key in self._reductions:
            return self._reductions[key]
        out = self._reduce(k, valid, r_scale)
        if len(self._reductions) > 256:  # masks of a long fault session: keep the memo bounded
            self._reductions.clear()
        self._reductions[key if valid is not None or r_scale is not None else k] = out
        return out

    def _reduce(
        self, k: int, valid: BoolArray | None, r_scale: FloatArray | None
    ) -> FeedbackReduction | None:
        assert self.affine is not None
        origin, weights = self.affine
        n_joints, m, n = self.n_joints, self.n_controls, self.n_state
        rows = np.arange(n_joints) if valid is None else np.flatnonzero(valid)
        r_f = self.r_f[k]
        if r_scale is not None:
            r_f = r_f * r_scale[:, None] * r_scale[None, :]
        r_sub = r_f[np.ix_(rows, rows)]
        reduced = feedback_as_position(weights[rows], r_sub)
        if reduced is None:
            return None
        t_sub, r_y = reduced
        t_map = np.zeros((m, n_joints))
        t_map[:, rows] = t_sub
        # C with |C e|^2 = e^T (R^-1 - R^-1 W R_y W^T R^-1) e on the valid rows: L^-1 (I - W T).
        residual = np.eye(rows.size) - weights[rows] @ t_sub
        chol = np.linalg.cholesky(r_sub)
        c_sub = np.linalg.solve(chol, residual)
        c_map = np.zeros((n_joints, n_joints))
        c_map[np.ix_(rows, rows)] = c_sub
        r_state = np.zeros((n, n))
        r_state[:m, :m] = r_y
        r_c = self.params[k].r_c
        for j in range(self.n_slots):
            lo = m * (1 + j)
            r_state[lo : lo + m, lo : lo + m] = r_c
        screen = np.concatenate([t_map, c_map])
        offset, residual_offset = t_map @ origin, screen[m:] @ origin
        screen_offset = np.concatenate([offset, residual_offset])
        out = FeedbackReduction(t_map, offset, r_y, r_state, screen, residual_offset, screen_offset)
        for value in out:
            value.flags.writeable = False
        return out


_STRUCTURE = ("dt", "d_f", "d_c", "transition", "clip_output", "constrain_to_box")


def filter_plan(params: SSHCParams | Sequence[SSHCParams]) -> FilterPlan:
    """The :class:`FilterPlan` of one or more parameter sets (memoised per tuple of objects).

    Raises
    ------
    ValueError
        If the sequence is empty, holds something other than SSHCParams, or its members do not share
        the map object and the structure fields (``dt``, ``d_f``, ``d_c``, ``transition``,
        ``clip_output``, ``constrain_to_box``).
    """
    members = (params,) if isinstance(params, SSHCParams) else tuple(params)
    key = tuple(id(p) for p in members)
    cached = _PLANS.get(key)
    if cached is not None and all(a is b for a, b in zip(cached.params, members, strict=True)):
        return cached
    plan = _build(members)
    if len(_PLANS) > 64:
        _PLANS.clear()
    _PLANS[key] = plan
    return plan


# Plans by the ids of their params (the plan keeps its params alive, so an id is never reused
# while its entry is here); bounded, so that sweeps over many params do not grow it without end.
_PLANS: dict[tuple[int, ...], FilterPlan] = {}


def _build(members: tuple[SSHCParams, ...]) -> FilterPlan:
    if not members:
        raise ValueError("params: needs at least one SSHCParams")
    for i, member in enumerate(members):
        if not isinstance(member, SSHCParams):
            raise ValueError(f"params[{i}]: expected SSHCParams, got {type(member).__name__}")
    first = members[0]
    for i, member in enumerate(members[1:], start=1):
        if member.synergy is not first.synergy:
            raise ValueError(f"params[{i}]: synergy must be the same object as params[0].synergy")
        for name in _STRUCTURE:
            if getattr(member, name) != getattr(first, name):
                raise ValueError(
                    f"params[{i}]: {name}={getattr(member, name)!r} differs from "
                    f"params[0].{name}={getattr(first, name)!r}"
                )
    g = first.synergy
    m, n_slots = first.n_controls, first.n_slots
    output = np.tile(first.dt * np.eye(m), (1, 1 + n_slots))
    output[:, :m] = np.eye(m)
    affine = g.affine()
    if affine is not None:
        affine = (np.array(affine[0], dtype=np.float64), np.array(affine[1], dtype=np.float64))
    box, limits = g.control_box, g.joint_limits
    arrays: dict[str, Any] = {
        "transition": np.array(first.F),
        "transition_t": np.ascontiguousarray(first.F.T),
        "q": np.stack([p.Q for p in members]),
        "q_p": np.stack([p.q_p for p in members]),
        "r": np.stack([p.R for p in members]),
        "r_f": np.stack([p.r_f for p in members]),
        "output": output,
    }
    diagonals = np.stack([np.diag(p.r_f).copy() for p in members])
    uncorrelated = all(np.array_equal(p.r_f, np.diag(np.diag(p.r_f))) for p in members)
    arrays["r_f_diagonal"] = diagonals if uncorrelated else None
    for value in arrays.values():
        if value is not None:
            value.flags.writeable = False
    if affine is not None:
        for value in affine:
            value.flags.writeable = False
    return FilterPlan(
        params=members,
        synergy=g,
        n_controls=m,
        n_joints=first.n_joints,
        n_slots=n_slots,
        n_state=first.n_state,
        n_meas=first.n_measurement,
        dt=float(first.dt),
        box=(np.array(box.lower), np.array(box.upper)) if first.constrain_to_box else None,
        limits=(np.array(limits.lower), np.array(limits.upper)) if first.clip_output else None,
        affine=affine,
        control_box=box,
        **arrays,
    )
