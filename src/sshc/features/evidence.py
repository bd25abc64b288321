"""Where the joint feedback puts the hand on the synergy manifold, for B members at once.

The weighted least-squares position from an estimate ``p``: with ``J = dG/dp`` at ``p``,
``e = p'_f - G(p)`` and the feedback covariance ``R_f`` restricted to the rows in use,

    z = p + (J^T R_f^-1 J)^+ J^T R_f^-1 e,      cov(z) = (J^T R_f^-1 J)^+.

For an affine map this is ``T (p'_f - q0)`` whatever ``p`` (the plan's
:class:`~sshc.estimation.plan.FeedbackReduction`). The pseudo-inverse leaves out a coordinate
that no used joint feels. Both restarts (:mod:`sshc.features.stall`, :mod:`sshc.features.push`)
weigh their evidence with it, on exactly the rows the filter uses.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from sshc._validate import BoolArray, FloatArray
from sshc.estimation.layout import FilterState
from sshc.estimation.plan import FeedbackReduction, FilterPlan

__all__ = [
    "FeedbackPositions",
    "evidence_from",
    "feedback_evidence",
    "feedback_positions",
    "reduced_evidence",
    "reduced_information",
    "reduced_position_row",
    "reduced_positions",
]


class FeedbackPositions(NamedTuple):
    """``positions`` (B, M), ``information`` ``J^T R^-1 J`` (B, M, M) and ``covariance`` its
    pseudo-inverse (B, M, M)."""

    positions: FloatArray
    information: FloatArray
    covariance: FloatArray


def feedback_positions(
    p: FloatArray, jacobian: FloatArray, residual: FloatArray, r_f: FloatArray
) -> FeedbackPositions:
    """The positions the feedback gives, from ``p`` (B, M), ``jacobian`` (B, N, M), the residual
    ``p'_f - G(p)`` (B, N) and ``r_f`` (B, N, N) (rows not used: zero rows of the Jacobian and
    residual, and a decoupled unit row of ``r_f``)."""
    return _positions(p, jacobian, np.linalg.solve(r_f, jacobian), residual)


def _positions(
    p: FloatArray, jacobian: FloatArray, r_inv_j: FloatArray, residual: FloatArray
) -> FeedbackPositions:
    """:func:`feedback_positions` given ``R_f^-1 J`` (B, N, M)."""
    information = np.swapaxes(jacobian, 1, 2) @ r_inv_j
    covariance: FloatArray
    if information.shape[1] == 1 and bool(np.all(information > 0.0)):
        covariance = 1.0 / information  # one coordinate: inv's own numbers, without its overhead
    elif not information.any():  # no joint used at all (a held step): the pseudo-inverse's zeros
        covariance = np.zeros_like(information)
    else:
        try:
            covariance = np.asarray(np.linalg.inv(information), dtype=np.float64)
        except np.linalg.LinAlgError:  # some member has a coordinate that no joint feels
            covariance = np.stack([_inverse(info) for info in information])
    score = (residual[:, None, :] @ r_inv_j)[:, 0]  # J^T R_f^-1 e, (B, M)
    step = (covariance @ score[:, :, None])[:, :, 0]
    return FeedbackPositions(p + step, information, covariance)


def _inverse(information: FloatArray) -> FloatArray:
    """One member's covariance: the inverse, or the pseudo-inverse where it is singular (as the
    member alone gets it)."""
    if not information.any():  # what pinv gives for no information, without its SVD
        return np.zeros_like(information)
    try:
        return np.asarray(np.linalg.inv(information), dtype=np.float64)
    except np.linalg.LinAlgError:
        return np.asarray(np.linalg.pinv(information), dtype=np.float64)


_INFORMATION: dict[int, tuple[object, FloatArray, dict[int, tuple[FloatArray, FloatArray]]]] = {}


def _entry(
    red: object, r_y: FloatArray
) -> tuple[object, FloatArray, dict[int, tuple[FloatArray, FloatArray]]]:
    entry = _INFORMATION.get(id(red))
    if entry is None or entry[0] is not red:
        if len(_INFORMATION) > 256:
            _INFORMATION.clear()
        entry = (red, np.linalg.inv(r_y), {})
        _INFORMATION[id(red)] = entry
    return entry


def _information(red: object, r_y: FloatArray) -> FloatArray:
    return _entry(red, r_y)[1]


def _broadcast(red: object, r_y: FloatArray, size: int) -> tuple[FloatArray, FloatArray]:
    """The information and covariance of a reduction for ``size`` members (read-only views)."""
    _, info, views = _entry(red, r_y)
    pair = views.get(size)
    if pair is None:
        m = r_y.shape[0]
        pair = (np.broadcast_to(info, (size, m, m)), np.broadcast_to(r_y, (size, m, m)))
        views[size] = pair
    return pair


def reduced_positions(red: FeedbackReduction, feedback: FloatArray) -> FloatArray:
    """``T p'_f - offset`` of an affine map's reduction ``red`` for ``feedback`` ``(..., B, N)``,
    ``(..., B, M)``: the positions of :func:`feedback_evidence` with every row used. Each
    ``(B, N)`` block gives the numbers it gives alone, so samples of several steps may be stacked
    on a leading axis and reduced in one call."""
    return feedback @ red.t_map.T - red.offset


#: Most joints whose product :func:`reduced_position_row` forms on Python floats (beyond them
#: numpy's one call costs less).
PYTHON_ROW_JOINTS = 4

RowFunction = Callable[[Sequence[float]], list[float]]
_ROWS: dict[int, tuple[object, RowFunction | None]] = {}


def _row_function(red: FeedbackReduction) -> RowFunction | None:
    """:func:`reduced_position_row`'s product for ``red`` on Python floats, or None where numpy's
    call is used: beyond :data:`PYTHON_ROW_JOINTS`, or where the Python sum does not give
    :func:`reduced_positions`' bits for ``red`` on this build (checked once, on fixed readings)."""
    entry = _ROWS.get(id(red))
    if entry is not None and entry[0] is red:
        return entry[1]
    t_map, offset = red.t_map, red.offset
    function: RowFunction | None = None
    if t_map.ndim == 2 and offset.shape == t_map.shape[:1] and t_map.shape[1] <= PYTHON_ROW_JOINTS:
        function = _python_rows(tuple(map(tuple, t_map.tolist())), tuple(offset.tolist()))
        trial = np.random.default_rng(0).normal(size=(64, t_map.shape[1])) * np.logspace(-4, 4, 64)[:, None]
        for row in trial:
            if function(row.tolist()) != reduced_positions(red, row[None])[0].tolist():
                function = None  # this build's product adds in another order: numpy's numbers
                break
    if len(_ROWS) > 256:
        _ROWS.clear()
    _ROWS[id(red)] = (red, function)
    return function


def _python_rows(rows: tuple[tuple[float, ...], ...], offset: tuple[float, ...]) -> RowFunction:
    """``reading -> T reading - offset`` on Python floats for up to four joints, each row's
    products added left to right (written out: a loop would cost more than numpy's call)."""
    pairs = tuple(zip(rows, offset, strict=True))
    n = len(rows[0])
    if n == 1:
        return lambda r: [t0 * r[0] - o for (t0,), o in pairs]
    if n == 2:
        return lambda r: [t0 * r[0] + t1 * r[1] - o for (t0, t1), o in pairs]
    if n == 3:
        return lambda r: [t0 * r[0] + t1 * r[1] + t2 * r[2] - o for (t0, t1, t2), o in pairs]
    return lambda r: [t0 * r[0] + t1 * r[1] + t2 * r[2] + t3 * r[3] - o for (t0, t1, t2, t3), o in pairs]


def reduced_position_row(red: FeedbackReduction, reading: Sequence[float]) -> list[float]:
    """:func:`reduced_positions` of one member's ``reading`` (N Python floats), as M Python floats:
    the same numbers, on Python floats where this build's product is found to add in their order
    (one member of a small map; numpy's call otherwise)."""
    function = _row_function(red)
    if function is None:
        return list(reduced_positions(red, np.array([reading], dtype=np.float64))[0].tolist())
    return function(reading)


def reduced_information(red: FeedbackReduction) -> FloatArray:
    """The information ``(1, M, M)`` of :func:`reduced_evidence` for one member (the same
    read-only array at every call)."""
    return _broadcast(red, red.r_y, 1)[0]


def reduced_evidence(red: FeedbackReduction, feedback: FloatArray) -> FeedbackPositions:
    """:class:`FeedbackPositions` of ``feedback`` ``(B, N)``, every row used, from the reduction
    ``red``; the information and covariance are the same read-only arrays at every call."""
    info, cov = _broadcast(red, red.r_y, feedback.shape[0])
    return FeedbackPositions(reduced_positions(red, feedback), info, cov)


def feedback_evidence(
    plan: FilterPlan, state: FilterState, feedback: FloatArray, valid: BoolArray | None
) -> FeedbackPositions:
    """:class:`FeedbackPositions` of ``feedback`` ``(B, N)`` on the rows of ``valid`` ``(B, N)``
    (None: all), seen from the state's current estimates."""
    if valid is None and plan.affine is not None and plan.size == 1:
        red = plan.reduction(0)
        if red is not None:
            return reduced_evidence(red, feedback)
    b, m = state.size, plan.n_controls
    if valid is not None and not valid.any():
        # No row in use (a held step, a blackout): the general form's numbers, without its
        # calls; its zeroed Jacobian gives zero information, covariance and step.
        none = np.zeros((b, m, m))
        return FeedbackPositions(state.x[:, :m] + 0.0, none, none.copy())
    params = state.group_param[state.group]
    if plan.affine is not None:
        out_pos = np.empty((b, m))
        out_info = np.empty((b, m, m))
        out_cov = np.empty((b, m, m))
        keys = [(int(params[i]), None if valid is None else valid[i].tobytes()) for i in range(b)]
        for key in dict.fromkeys(keys):
            rows = np.array([k == key for k in keys])
            red = plan.reduction(key[0], None if valid is None else valid[rows][0])
            if red is None:
                return _general(plan, state, feedback, valid)
            fb = np.where(np.isfinite(feedback[rows]), feedback[rows], 0.0)
            out_pos[rows] = fb @ red.t_map.T - red.offset
            out_cov[rows] = red.r_y
            out_info[rows] = _information(red, red.r_y)
        return FeedbackPositions(out_pos, out_info, out_cov)
    return _general(plan, state, feedback, valid)


def _general(
    plan: FilterPlan, state: FilterState, feedback: FloatArray, valid: BoolArray | None
) -> FeedbackPositions:
    m = plan.n_controls
    p = np.ascontiguousarray(state.x[:, :m])
    return evidence_from(plan, p, state.group_param[state.group], feedback, valid)


def evidence_from(
    plan: FilterPlan, p: FloatArray, params: NDArray[np.intp], feedback: FloatArray, valid: BoolArray | None
) -> FeedbackPositions:
    """:class:`FeedbackPositions` of ``feedback`` ``(B, N)`` on the rows of ``valid`` (None: all),
    linearised at ``p`` ``(B, M)``, member ``b`` with parameter set ``params[b]``: the general form of
    :func:`feedback_evidence`, whatever the map. Each member's numbers are those it gets alone, so
    samples of several steps may be stacked on the leading axis and located in one call."""
    value, jac = plan.linearise(p)
    residual = feedback - value
    use = np.isfinite(residual) & np.isfinite(jac).all(axis=2)
    if valid is not None:
        use &= valid
    plain = bool(use.all())
    if not plain:
        jac = jac.copy()
        jac[~use] = 0.0
        residual = np.where(use, residual, 0.0)
    if plan.r_f_diagonal is not None:  # uncorrelated noise: R_f^-1 J is a division
        variance = plan.r_f_diagonal[params]
        if not plain:
            variance = np.where(use, variance, 1.0)
        return _positions(p, jac, jac / variance[:, :, None], residual)
    r_f = plan.r_f[params].copy()
    if not plain:
        cut = ~use
        r_f[cut[:, :, None] | cut[:, None, :]] = 0.0
        diag = r_f.reshape(r_f.shape[0], -1)[:, :: plan.n_joints + 1]
        diag[cut] = 1.0
    return feedback_positions(p, jac, residual, r_f)
