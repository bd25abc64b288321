"""The one SSHC filter: one step of Eq. 10-19 for B members, over a plan, with any kernel.

The step is split where features act on it (:mod:`sshc.features`):

1. :func:`predict_step` shifts the command ``v_c[k]`` into each member's window (Eq. 8-9; a NaN
   entry is a missing command), predicts (Eq. 10-11, ``Q_p`` scaled per member if asked) and
   linearises a map that is not affine at the predicted positions (a member whose ``G`` is not
   finite there loses its feedback rows for this step);
2. :func:`condition_step` conditions on the feedback rows each member uses and the present
   command rows (Eq. 12-16), with the feedback noise scaled per member if asked; it may be called
   again on the same prediction with other rows (gating);
3. :func:`finish_step` projects the estimate onto the control box and forms Eq. 18-19.

Members whose masks or noise factors differ stop sharing a covariance
(:func:`~sshc.estimation.layout.split_groups`); members of an affine map with the same model keep
sharing it. :func:`filter_step` runs the three without features: the paper's filter.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from sshc._validate import BoolArray, FloatArray
from sshc.estimation.kernels.base import Kernel, Linearisation, Measurement, Posterior, Prior
from sshc.estimation.layout import FilterState, split_groups
from sshc.estimation.plan import FilterPlan

__all__ = [
    "Predicted",
    "condition_step",
    "filter_step",
    "finish_step",
    "joint_commands",
    "output_positions",
    "predict_step",
]


class Predicted(NamedTuple):
    """A step after its prediction.

    Attributes
    ----------
    state : FilterState
        The previous posterior with this step's command windows, in this step's layout.
    prior : Prior
        The prediction (Eq. 10-11).
    window : ndarray, shape (B, L M)
        The new command windows, flattened, missing entries as 0.
    window_valid : ndarray of bool, shape (B, L M), or None
        Which window entries are present (None: all).
    linearisation : Linearisation or None
        ``G`` and ``dG/dp`` at the predicted positions (None for an affine map).
    model_fault : ndarray of bool, shape (B,)
        Members whose ``G`` or Jacobian was not finite at the prediction.
    q_scale : ndarray, shape (B,), or None
    """

    state: FilterState
    prior: Prior
    window: FloatArray
    window_valid: BoolArray | None
    linearisation: Linearisation | None
    model_fault: BoolArray
    q_scale: FloatArray | None


def _key_rows(*arrays: np.ndarray | None) -> list[bytes] | None:
    present = [a for a in arrays if a is not None]
    if not present:
        return None
    b = present[0].shape[0]
    flat = [np.ascontiguousarray(a).reshape(b, -1).view(np.uint8) for a in present]
    rows = np.concatenate(flat, axis=1) if len(flat) > 1 else flat[0]
    return [row.tobytes() for row in rows]


def _per_group(state: FilterState, values: np.ndarray | None) -> np.ndarray | None:
    """Each group's value: that of its first member (members of a group share it by construction)."""
    if values is None or state.size == 1:  # one member: its own group's
        return values
    first = np.zeros(state.P.shape[0], dtype=np.intp)
    first[state.group[::-1]] = np.arange(state.size)[::-1]
    return values[first]


def predict_step(
    kernel: Kernel,
    plan: FilterPlan,
    state: FilterState,
    command: FloatArray,
    q_scale: FloatArray | None = None,
) -> Predicted:
    """Shift ``command`` ``(B, M)`` into the windows and predict (see the module docstring).

    ``q_scale`` ``(B,)`` multiplies each member's ``Q_p`` for this prediction (None: 1).
    """
    b, m = state.size, plan.n_controls
    windows = np.concatenate((state.commands[:, 1:], command[:, None]), axis=1)
    window = windows.reshape(b, -1)
    window_valid = None
    if not math.isfinite(window.sum()) and not np.isfinite(window).all():
        window_valid = np.isfinite(window)
        window = np.where(window_valid, window, 0.0)
    if q_scale is not None and (q_scale == 1.0).all():
        q_scale = None
    state = FilterState(state.x, state.P, windows, state.group, state.group_param)
    if q_scale is not None and state.P.shape[0] != state.size:
        state = split_groups(state, _key_rows(q_scale))
    prior = kernel.predict(plan, state, _per_group(state, q_scale))
    linearisation = None
    fault = np.zeros(b, dtype=bool)
    if plan.affine is None:
        value, jac = plan.linearise(np.ascontiguousarray(prior.x[:, :m]))
        fault = np.asarray(~(np.isfinite(value).all(axis=1) & np.isfinite(jac).reshape(b, -1).all(axis=1)))
        if fault.any():
            value = np.where(fault[:, None], 0.0, value)
            jac = np.where(fault[:, None, None], 0.0, jac)
        linearisation = Linearisation(value, jac)
    return Predicted(state, prior, window, window_valid, linearisation, fault, q_scale)


def condition_step(
    kernel: Kernel,
    plan: FilterPlan,
    predicted: Predicted,
    feedback: FloatArray,
    feedback_valid: BoolArray | None = None,
    r_scale: FloatArray | None = None,
    *,
    nis: bool = True,
) -> tuple[Predicted, Posterior]:
    """Condition the prediction on ``feedback`` ``(B, N)`` (Eq. 12-16).

    ``feedback_valid`` ``(B, N)`` marks the rows each member uses (None: all; members with a model
    fault use none); ``r_scale`` ``(B, N)`` scales the feedback noise sd per row. Returns the
    prediction in the layout it was conditioned in, and the posterior.
    """
    fault = predicted.model_fault
    if predicted.linearisation is not None and fault.any():
        base = np.ones(feedback.shape, dtype=bool) if feedback_valid is None else feedback_valid
        feedback_valid = base & ~fault[:, None]
    if feedback_valid is not None:
        if feedback_valid.all():
            feedback_valid = None
        else:
            feedback = np.where(feedback_valid, feedback, 0.0)
    if r_scale is not None and (r_scale == 1.0).all():
        r_scale = None
    state = predicted.state
    keys = _key_rows(feedback_valid, predicted.window_valid, r_scale) if state.shared else None
    if keys is not None:
        split = split_groups(state, keys)
        if split.P.shape[0] != state.P.shape[0]:
            old_group = np.zeros(split.P.shape[0], dtype=np.intp)
            old_group[split.group] = state.group
            prior = predicted.prior
            predicted = predicted._replace(state=split, prior=Prior(prior.x, prior.P[old_group]))
            state = split
    measurement = Measurement(
        feedback,
        predicted.window,
        _per_group(state, feedback_valid),
        _per_group(state, predicted.window_valid),
        _per_group(state, r_scale),
        nis,
    )
    posterior = kernel.condition_on(plan, state, predicted.prior, measurement, predicted.linearisation)
    return predicted, posterior


def output_positions(plan: FilterPlan, x: FloatArray) -> FloatArray:
    """Eq. 19 for every member: ``p[k+d_c+1]`` ``(B, M)`` from means ``x`` ``(B, n)``, in the box."""
    position = x @ plan.output.T
    if plan.box is not None:
        np.maximum(position, plan.box[0], out=position)
        np.minimum(position, plan.box[1], out=position)
    return position


def joint_commands(plan: FilterPlan, position: FloatArray) -> FloatArray:
    """Eq. 18: ``G(p)`` ``(B, N)`` at ``position`` ``(B, M)``, clipped to the joint limits."""
    if plan.affine is not None:
        q = position @ plan.affine[1].T
        q += plan.affine[0]
    else:
        q = np.asarray(plan.synergy.evaluate_batch(position), dtype=np.float64)
    if plan.limits is not None:
        np.maximum(q, plan.limits[0], out=q)
        np.minimum(q, plan.limits[1], out=q)
    return q


def finish_step(plan: FilterPlan, predicted: Predicted, posterior: Posterior) -> FilterState:
    """The posterior as the next state, its positions projected onto the control box."""
    x = posterior.x
    if plan.box is not None:
        p = x[:, : plan.n_controls]
        np.maximum(p, plan.box[0], out=p)
        np.minimum(p, plan.box[1], out=p)
    s = predicted.state
    return FilterState(x, posterior.P, s.commands, s.group, s.group_param)


def filter_step(
    kernel: Kernel, plan: FilterPlan, state: FilterState, feedback: FloatArray, command: FloatArray
) -> tuple[FilterState, FloatArray]:
    """The paper's filter, one step for B members: the new state and the joint commands ``(B, N)``."""
    predicted = predict_step(kernel, plan, state, command)
    predicted, posterior = condition_step(kernel, plan, predicted, feedback)
    new = finish_step(plan, predicted, posterior)
    return new, joint_commands(plan, output_positions(plan, new.x))
