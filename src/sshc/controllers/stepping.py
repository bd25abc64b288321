"""One step of a controller with features: the filter's stages and the feature hooks between them.

:func:`feature_step` runs the screen and restart hooks, the prediction and the update (the
kernel's fused step where it applies), the gate, the after hooks, Eq. 18-19 and the guard, on a
:class:`~sshc.features.base.Step`, and returns it with the features' new states. It holds no
state: :class:`~sshc.controllers.sshc.BatchedSSHC` keeps what it returns. What the step runs is
fixed when the controller is built (:class:`Stages`).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from typing import Any, NamedTuple

import numpy as np

from sshc._validate import BoolArray, FloatArray
from sshc.controllers.recovery import finite_or_kept, skipped_update
from sshc.estimation.filter import (
    Predicted,
    condition_step,
    finish_step,
    joint_commands,
    output_positions,
    predict_step,
)
from sshc.estimation.kernels import Kernel
from sshc.estimation.kernels.base import Posterior
from sshc.estimation.layout import FilterState
from sshc.estimation.plan import FilterPlan
from sshc.features.base import Step

__all__ = ["Formed", "Stages", "feature_step"]

Hooks = Mapping[str, tuple[tuple[int, Callable[..., Any]], ...]]


class Stages(NamedTuple):
    """What a controller's step runs, fixed when it is built.

    Attributes
    ----------
    plan : FilterPlan
    kernel : Kernel
    hooks : mapping of str to tuple of (int, callable)
        For each hook point, the (feature index, bound method) of the features that have it.
    fused, fused_held : callable or None
        The kernel's whole step and its held step, where it has them.
    unmasked : ndarray of bool, shape (B,)
        A read-only all-False mask (no member held).
    screens, gates : bool
        Whether some feature screens the inputs, and whether some feature gates the update.
    """

    plan: FilterPlan
    kernel: Kernel
    hooks: Hooks
    fused: Callable[..., Any] | None
    fused_held: Callable[..., Any] | None
    unmasked: BoolArray
    screens: bool
    gates: bool


class Formed(NamedTuple):
    """Eq. 18-19's outputs of a step before the guard, and the means ``x`` (B, n) they came from:
    a later step whose means are the same array has the same outputs."""

    x: FloatArray
    position: FloatArray
    joint_command: FloatArray


def _read_covariance(
    stages: Stages,
    step: Step,
    before: Predicted,
    read: tuple[Predicted, Posterior],
    usable: BoolArray,
    fb: FloatArray,
) -> tuple[Predicted, Posterior]:
    """The step's prediction and posterior with the means of its update (rows
    :attr:`~sshc.features.base.Step.feedback_used`) and the covariance of the update that also
    reads the outliers (:attr:`~sshc.features.base.Step.outliers`); ``before`` is the prediction
    and ``read`` the update on ``usable``, the rows before any gate."""
    assert step.outliers is not None and step.posterior is not None and step.feedback_used is not None
    rows = step.feedback_used | step.outliers
    predicted, posterior = read
    if not np.array_equal(rows, usable):  # not the rows of the update before the gate (a jump)
        full = None if rows.all() else rows
        predicted, posterior = condition_step(
            stages.kernel, stages.plan, before, fb, full, step.r_scale, nis=False
        )
    masked = step.posterior
    return predicted, Posterior(masked.x, posterior.P, masked.feedback_nis)


def feature_step(
    stages: Stages,
    state: FilterState,
    feature_states: list[Any],
    fb: FloatArray,
    cmd: FloatArray,
    formed: Formed | None = None,
) -> tuple[Step, list[Any], Formed | None]:
    """One step from ``state`` and the features' states on ``p'_f[k]`` (B, N) and ``v_c[k]`` (B, M).

    ``formed`` is what the previous step returned last. Returns the step (its ``state``,
    ``position`` and ``joint_command`` the new ones), the features' new states and this step's
    :class:`Formed` (None where the kernel's fused step formed the outputs: its means are new
    arrays at every step). Neither ``state`` nor ``feature_states`` is changed.
    """
    plan, kernel, hooks = stages.plan, stages.kernel, stages.hooks
    states = list(feature_states)
    step = Step(plan, state, fb, cmd)
    if not stages.screens:  # checked finite by checked_inputs
        step.feedback_finite = step.command_finite = True
    for i, hook in hooks["screen"]:
        states[i] = hook(states[i], step)
    for i, hook in hooks["restart"]:
        states[i] = hook(states[i], step)
    step.started()
    if step.state.x is not step.initial_state.x:  # a restart hook moved some estimate
        m = plan.n_controls
        moved = np.any(step.state.x[:, :m] != step.initial_state.x[:, :m], axis=1)
        step.restarted = moved if moved.any() else None
    for i, hook in hooks["noise"]:
        factor = hook(states[i], step)
        if factor is not None:
            step.q_scale = factor if step.q_scale is None else step.q_scale * factor
    usable = step.usable_feedback()
    rows = None if step.feedback_finite and step.feedback_valid is None else usable
    if rows is not None and usable.all():
        rows = None
    wants_nis = stages.gates
    done = None
    if stages.fused is not None and step.r_scale is None:
        # The kernel's whole step where it applies: the same numbers as the stages below.
        if rows is None and step.q_scale is None:
            done = stages.fused(plan, step.state, fb, step.command, nis=wants_nis)
        elif stages.fused_held is not None:  # rows left out, Q_p scaled: a held step
            done = stages.fused_held(plan, step.state, fb, step.command, rows, step.q_scale)
    try:
        if done is not None:
            s = step.state
            windows = FilterState(s.x, s.P, done.state.commands, s.group, s.group_param)
            predicted = Predicted(windows, done.prior, done.window, None, None, stages.unmasked, None)
            posterior = Posterior(done.state.x, done.state.P, done.feedback_nis)
            before = predicted
        else:
            predicted = predict_step(kernel, plan, step.state, step.command, step.q_scale)
            step.predicted = before = predicted
            predicted, posterior = condition_step(
                kernel, plan, predicted, fb, rows, step.r_scale, nis=wants_nis
            )
        step.predicted, step.posterior = predicted, posterior
        step.nis_computed = wants_nis
        step.feedback_used = usable
        read = (predicted, posterior)  # the update on every usable row
        for i, hook in hooks["gate"]:
            states[i], gated = hook(states[i], step)
            if gated is not None:
                done = None
                predicted, posterior = condition_step(kernel, plan, predicted, fb, gated, step.r_scale)
                step.predicted, step.posterior, step.feedback_used = predicted, posterior, gated
        if step.outliers is not None and step.outliers.any():
            done = None
            predicted, posterior = _read_covariance(stages, step, before, read, usable, fb)
            step.predicted, step.posterior = predicted, posterior
        if done is not None:
            # Its covariance is the memo's, from a step that passed the check in full.
            new_state = done.state
            if not math.isfinite(new_state.x.sum()):
                new_state = finite_or_kept(new_state, state, step, screened=stages.screens)
        else:
            new_state = finite_or_kept(
                finish_step(plan, predicted, posterior), state, step, screened=stages.screens
            )
    except np.linalg.LinAlgError:
        if not stages.screens:
            raise
        step.nis_computed = False  # no update was made
        new_state = finite_or_kept(skipped_update(plan, step, state), state, step, screened=stages.screens)
    step.state = new_state
    for i, hook in hooks["after"]:
        states[i] = hook(states[i], step)
    x = step.state.x
    out: Formed | None = None
    if done is not None and x is done.state.x:  # Eq. 18-19 as the fused step formed them
        step.position, step.joint_command = done.position, done.joint_command
    elif formed is not None and x is formed.x:  # the means a held rest left as they were
        step.position, step.joint_command = formed.position.copy(), formed.joint_command.copy()
        out = formed
    else:
        step.position = output_positions(plan, x)
        try:
            step.joint_command = joint_commands(plan, step.position)
        except Exception:  # G is user code; the guard holds the last safe output
            if not hooks["guard"]:
                raise
            step.joint_command = np.full((x.shape[0], plan.n_joints), np.nan)
        # Copies: the step's own arrays go to the caller, who may write them.
        out = Formed(x, step.position.copy(), step.joint_command.copy())
    for i, hook in hooks["guard"]:
        states[i] = hook(states[i], step)
    return step, states, out
