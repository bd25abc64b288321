"""The structured kernel's whole step for one member whose update is the general one from the memo.

A held step (the watchdog holding the hand, the feedback left out) or a step with some feedback
rows missing conditions on the command rows and the rows left, with ``Q_p`` scaled (0 while the
member is blind): the general update of :mod:`sshc.estimation.kernels.structured`. Its factors
depend only on the predicted covariance and the rows, and the memo keeps them with the
prediction once the composed step has formed them. Where both are there, this is the step of
:func:`~sshc.estimation.filter.predict_step`, :func:`~sshc.estimation.filter.condition_step` and
:func:`~sshc.estimation.filter.finish_step` with the same operations in the same order (the same
bits, tested), without the stages' bookkeeping.
"""

from __future__ import annotations

import math

import numpy as np

from sshc._validate import BoolArray, FloatArray
from sshc.estimation.kernels.base import FusedStep, Prior
from sshc.estimation.layout import FilterState
from sshc.estimation.plan import FilterPlan

__all__ = ["fused_held_step"]


def fused_held_step(
    plan: FilterPlan,
    state: FilterState,
    feedback: FloatArray,
    command: FloatArray,
    rows: BoolArray | None,
    q_scale: FloatArray | None,
) -> FusedStep | None:
    """The whole step (Eq. 8-19) of one member of an affine map on the feedback rows ``rows``
    ``(1, N)`` (None: all) with ``Q_p`` scaled by ``q_scale`` ``(1,)`` (None: 1), or None where
    it does not apply: more than one member, missing command entries in the window, or the memo
    without this covariance's prediction or its general factors for these rows."""
    if state.x.shape[0] != 1 or state.P.shape[0] != 1 or plan.affine is None:
        return None
    k = int(state.group_param[0])
    scale = 1.0 if q_scale is None else float(q_scale[0])
    entry = plan.memo.get((state.P.tobytes(), k, scale))  # the key of the kernel's predict
    if entry is None:
        return None
    n_joints, m = plan.n_joints, plan.n_controls
    valid = np.ones((1, plan.n_meas), dtype=bool)
    if rows is not None:
        valid[:, :n_joints] = rows
    factors = entry[1].get(("general", k, valid.tobytes()))
    if factors is None or not math.isfinite(factors[3].sum()):
        return None
    windows = np.concatenate((state.commands[:, 1:], command[:, None]), axis=1)
    window = windows.reshape(1, -1)
    if not math.isfinite(window.sum()):
        return None
    chol_inv, _, a, p_post = factors
    x_prior = state.x @ plan.transition_t
    origin, weights = plan.affine
    value = x_prior[:, :m] @ weights.T + origin
    nu = np.empty((1, plan.n_meas))
    np.subtract(feedback, value, out=nu[:, :n_joints])
    np.subtract(window, x_prior[:, m:], out=nu[:, n_joints:])
    if rows is not None:
        nu[~valid] = 0.0  # a dropped row has no innovation
    u = nu @ chol_inv.T
    x = x_prior + u @ a[0]
    feedback_nis = np.einsum("bi,bi->b", u[:, :n_joints], u[:, :n_joints])
    if plan.box is not None:
        p = x[:, :m]
        np.maximum(p, plan.box[0], out=p)
        np.minimum(p, plan.box[1], out=p)
    new = FilterState(x, p_post, windows, state.group, state.group_param)
    position = x @ plan.output.T
    if plan.box is not None:
        np.maximum(position, plan.box[0], out=position)
        np.minimum(position, plan.box[1], out=position)
    q = position @ weights.T
    q += origin
    if plan.limits is not None:
        np.maximum(q, plan.limits[0], out=q)
        np.minimum(q, plan.limits[1], out=q)
    return FusedStep(new, position, q, Prior(x_prior, entry[0], entry), window, feedback_nis)
