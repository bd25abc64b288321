"""The innovations of the one SSHC filter: per step, per measurement block, with their covariance.

At step k the filter predicts ``x`` ``(n,)`` with covariance ``P`` and measures
``z = [p'_f, command window]`` through ``H = blockdiag(J, I)`` with noise ``R`` (Eq. 9, 12-13).
The innovation is ``e = z - h(x)`` and its covariance ``S = H P H^T + R`` on the rows the step
used (missing feedback or command rows are left out, so the degrees of freedom change from step
to step). :func:`step_innovations` computes them from the filter's own :class:`Predicted`, never
by stepping a copy of the filter: the filter is run by :func:`filter_innovations` (the filter
alone, through :func:`~sshc.estimation.filter.predict_step` and
:func:`~sshc.estimation.filter.condition_step`) or read from a controller's last step.
"""

from __future__ import annotations

import dataclasses
import math
from typing import NamedTuple

import numpy as np

from sshc._validate import BoolArray, FloatArray
from sshc.estimation.filter import Predicted, condition_step, finish_step, predict_step
from sshc.estimation.kernels import get_kernel
from sshc.estimation.kernels.base import Kernel
from sshc.estimation.layout import FilterState, initial_filter_state
from sshc.estimation.model import SSHCParams
from sshc.estimation.plan import FilterPlan, filter_plan

__all__ = [
    "InnovationRecord",
    "StepInnovations",
    "aligned_commands",
    "aligned_model",
    "filter_innovations",
    "step_innovations",
]

_LOG_2PI = math.log(2.0 * math.pi)
_ONE_GROUP = np.zeros(1, dtype=np.intp)  # the first member of the one group: member 0


class StepInnovations(NamedTuple):
    """One step's innovations for B members (``m = N + L M`` measurement rows).

    The fields:

    standardised : ndarray, shape (B, m)
        ``e_i / sqrt(S_ii)`` per row, NaN on rows the step did not use.
    nis_feedback, nis_commands, nis : ndarray, shape (B,)
        ``e^T S^-1 e`` over the feedback rows, the command rows and all used rows.
    dof_feedback, dof_commands : ndarray of int, shape (B,)
        How many feedback and command rows the step used.
    log_det : ndarray, shape (B,)
        ``log det S`` over all used rows.
    """

    standardised: FloatArray
    nis_feedback: FloatArray
    nis_commands: FloatArray
    nis: FloatArray
    dof_feedback: np.ndarray
    dof_commands: np.ndarray
    log_det: FloatArray

    @property
    def log_likelihood(self) -> FloatArray:
        """``log N(e; 0, S)`` per member, shape (B,)."""
        dof = self.dof_feedback + self.dof_commands
        return -0.5 * (self.nis + self.log_det + dof * _LOG_2PI)


def _whiten(chol: FloatArray, group: np.ndarray, e: FloatArray) -> FloatArray:
    """``L_g^-1 e_b`` for members ``b`` of groups ``group`` ``(B,)``, shape (B, k)."""
    g, b = chol.shape[0], e.shape[0]
    if b % g == 0 and np.array_equal(group, np.repeat(np.arange(g), b // g)):
        rhs = e.reshape(g, b // g, -1).transpose(0, 2, 1)
        return np.linalg.solve(chol, rhs).transpose(0, 2, 1).reshape(b, -1)
    return np.linalg.solve(chol[group], e[..., None])[..., 0]


def _quadratic(
    s: FloatArray, valid: BoolArray | None, group: np.ndarray, e: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """``e^T S^-1 e`` per member and ``log det S`` per group over the valid rows ``(G, k)``."""
    if valid is not None:
        if (valid == valid[0]).all():  # one mask for every group: take its rows
            rows = np.flatnonzero(valid[0])
            if rows.size == 0:
                return np.zeros(e.shape[0]), np.zeros(s.shape[0])
            s, e = s[:, rows][:, :, rows], e[:, rows]
        else:  # the other rows as independent unit rows with a zero innovation
            both = valid[:, :, None] & valid[:, None, :]
            s = np.where(both, s, np.eye(s.shape[-1]))
            e = np.where(valid[group], e, 0.0)
    chol = np.linalg.cholesky(s)
    w = _whiten(chol, group, e)
    log_det = 2.0 * np.log(np.diagonal(chol, axis1=-2, axis2=-1)).sum(axis=-1)
    return np.einsum("bi,bi->b", w, w), log_det


def _block_nis(s: FloatArray, valid: BoolArray | None, group: np.ndarray, e: FloatArray) -> FloatArray:
    """``e^T S^-1 e`` per member over the valid rows: :func:`_quadratic` without the log det."""
    if valid is None and s.shape[0] == 1:  # one covariance (a controller): one solve
        return np.einsum("bi,bi->b", e, np.linalg.solve(s[0], e.T).T)
    return _quadratic(s, valid, group, e)[0]


def _per_group_rows(values: BoolArray | None, first: np.ndarray) -> BoolArray | None:
    return None if values is None else values[first]


def step_innovations(
    plan: FilterPlan,
    predicted: Predicted,
    feedback: FloatArray,
    feedback_used: BoolArray | None = None,
    r_scale: FloatArray | None = None,
    *,
    blocks: bool = True,
    totals: bool = True,
    feedback_nis: FloatArray | None = None,
) -> StepInnovations:
    """The innovations of one conditioned step (the ``predicted`` that :func:`condition_step` returned).

    ``feedback`` ``(B, N)`` as given to the filter; ``feedback_used`` ``(B, N)`` the rows the
    update used (None: all; members with a model fault use none); ``r_scale`` ``(B, N)`` the
    factors on the feedback noise sd (None: 1). Members of one covariance group share their
    masks and noise factors (the filter splits groups where they differ), so ``S`` is formed per
    group. ``blocks=False`` skips the per-block NIS and the standardised rows (left NaN), which a
    likelihood does not need; ``totals=False`` skips the joint ``S`` of all rows (``nis``,
    ``log_det`` and the standardised rows left NaN), which a live per-block monitor does not need.
    ``feedback_nis`` ``(B,)``, the feedback block's NIS as the update computed it on the same rows
    (``Posterior.feedback_nis``), is taken as it is instead of being formed again (``totals=False``).
    """
    if not (blocks or totals):
        raise ValueError("step_innovations: blocks and totals cannot both be off")
    if feedback_nis is not None and totals:
        raise ValueError("step_innovations: feedback_nis is taken only with totals=False")
    state, prior = predicted.state, predicted.prior
    m, n_joints = plan.n_controls, plan.n_joints
    b, n_groups = state.size, prior.P.shape[0]
    group = state.group
    if n_groups == 1:
        first = _ONE_GROUP
    else:
        first = np.zeros(n_groups, dtype=np.intp)
        first[group[::-1]] = np.arange(b)[::-1]
    p = prior.P
    x = prior.x
    s_ff = e_f = jac = None
    if feedback_nis is None:  # the feedback block's S and e (not needed when its NIS is given)
        if predicted.linearisation is None:
            assert plan.affine is not None
            origin, weights = plan.affine
            value: FloatArray = x[:, :m] @ weights.T + origin
            jac = np.broadcast_to(weights, (n_groups, n_joints, m))
        else:
            value = predicted.linearisation.value
            jac = predicted.linearisation.jacobian[first]
        r_f = plan.r_f[state.group_param]  # (G, N, N)
        if r_scale is not None:
            scale = r_scale[first]
            r_f = r_f * scale[:, :, None] * scale[:, None, :]
        s_ff = jac @ p[:, :m, :m] @ jac.transpose(0, 2, 1) + r_f
        e_f = feedback - value
    if n_groups == 1:
        r_c = plan.params[int(state.group_param[0])].r_c[None]  # (1, M, M)
    else:
        r_c = np.stack([plan.params[int(k)].r_c for k in state.group_param])  # (G, M, M)
    s_cc = p[:, m:, m:].copy()
    for j in range(plan.n_slots):
        s_cc[:, m * j : m * (j + 1), m * j : m * (j + 1)] += r_c
    fb_valid = feedback_used
    if predicted.model_fault.any():
        base = np.ones((b, n_joints), dtype=bool) if fb_valid is None else fb_valid
        fb_valid = base & ~predicted.model_fault[:, None]
    e_c = predicted.window - x[:, m:]
    fv, cv = _per_group_rows(fb_valid, first), _per_group_rows(predicted.window_valid, first)
    dof_f = np.full(b, n_joints) if fv is None else fv.sum(axis=1)[group]
    dof_c = np.full(b, e_c.shape[1]) if cv is None else cv.sum(axis=1)[group]
    nis = np.full(b, np.nan)
    log_det = np.full(n_groups, np.nan)
    standardised = np.full((b, n_joints + e_c.shape[1]), np.nan)
    if totals:
        assert s_ff is not None and e_f is not None and jac is not None
        s_fc = jac @ p[:, :m, m:]
        s = np.concatenate(
            [
                np.concatenate([s_ff, s_fc], axis=2),
                np.concatenate([s_fc.transpose(0, 2, 1), s_cc], axis=2),
            ],
            axis=1,
        )
        s = 0.5 * (s + s.transpose(0, 2, 1))
        e = np.concatenate([e_f, e_c], axis=1)
        valid = None
        if fv is not None or cv is not None:
            valid = np.concatenate(
                [
                    np.ones((n_groups, n_joints), dtype=bool) if fv is None else fv,
                    np.ones((n_groups, e_c.shape[1]), dtype=bool) if cv is None else cv,
                ],
                axis=1,
            )
        nis, log_det = _quadratic(s, valid, group, e)
        if blocks:
            standardised = e / np.sqrt(np.diagonal(s, axis1=1, axis2=2))[group]
            if valid is not None:
                standardised = np.where(valid[group], standardised, np.nan)
    if blocks:
        given = np.asarray(feedback_nis, dtype=np.float64)
        nis_f = _block_nis(s_ff, fv, group, e_f) if s_ff is not None and e_f is not None else given
        nis_c = _block_nis(s_cc, cv, group, e_c)
    else:
        nis_f = nis_c = np.full(b, np.nan)
    return StepInnovations(standardised, nis_f, nis_c, nis, dof_f, dof_c, log_det[group])


class InnovationRecord(NamedTuple):
    """Innovations over T steps for B members, time-major (fields as in :class:`StepInnovations`).

    ``standardised`` is ``(T, B, m)`` or None when not kept; the others are ``(T, B)``.
    """

    standardised: FloatArray | None
    nis_feedback: FloatArray
    nis_commands: FloatArray
    nis: FloatArray
    dof_feedback: np.ndarray
    dof_commands: np.ndarray
    log_det: FloatArray

    @property
    def log_likelihood(self) -> FloatArray:
        """The innovation log-likelihood of each member's whole record, shape (B,)."""
        dof = self.dof_feedback + self.dof_commands
        return -0.5 * (self.nis + self.log_det + dof * _LOG_2PI).sum(axis=0)


def _as_batch(name: str, value: FloatArray, dim: int) -> FloatArray:
    arr = np.asarray(value, dtype=np.float64)
    if arr.ndim == 2:
        arr = arr[:, None, :]
    if arr.ndim != 3 or arr.shape[2] != dim:
        raise ValueError(f"{name}: expected shape (T, {dim}) or (T, S, {dim}), got {np.shape(value)}")
    return arr


def aligned_model(params: SSHCParams) -> SSHCParams:
    """``params`` without delays (``d_f = d_c = 0``): the time-aligned form of its model.

    With the ``"shift"`` transition, ``p'[k] = p[k-d_f]`` and ``v'[k] = v[k-d_f]`` follow the
    same random walks (``Q_p``, ``Q_v``), the feedback measures ``G(p'[k])`` and the command
    ``v_c[k - d_f - d_c]`` measures ``v'[k]``: the same model, one velocity slot instead of
    ``L``, each command conditioned on once.
    """
    if params.transition != "shift":
        raise ValueError(
            "transition: conditioning on each command once needs the 'shift' transition, "
            f"got {params.transition!r}"
        )
    return dataclasses.replace(params, d_f=0, d_c=0)


def aligned_commands(commands: FloatArray, lag: int) -> FloatArray:
    """``commands`` ``(T, ...)`` delayed by ``lag`` steps, the first ``lag`` rows missing (NaN)."""
    arr = np.asarray(commands, dtype=np.float64)
    if lag == 0:
        return arr
    out = np.full(arr.shape, np.nan)
    out[lag:] = arr[: arr.shape[0] - lag]
    return out


def filter_innovations(
    params: SSHCParams | list[SSHCParams] | tuple[SSHCParams, ...],
    feedback: FloatArray,
    commands: FloatArray,
    *,
    initial_position: FloatArray | None = None,
    initial_variance: float = 1e-4,
    commands_once: bool = False,
    aligned: bool = False,
    keep_standardised: bool = True,
    kernel: str | Kernel = "structured",
) -> InnovationRecord:
    """Run the filter alone (no features) over recorded data and collect its innovations.

    Parameters
    ----------
    params : SSHCParams or sequence of K SSHCParams
        The model(s); with K sets and S sessions the record has ``B = K S`` members, member
        ``k S + s`` being set ``k`` on session ``s``.
    feedback : ndarray, shape (T, N) or (T, S, N)
        Joint feedback per step; NaN marks a missing row.
    commands : ndarray, shape (T, M) or (T, S, M)
        Command velocities per step; NaN marks a missing command.
    initial_position : ndarray, shape (M,) or (S, M), optional
        Where the filter starts (at rest); default the box's clip of 0, as a controller resets.
    initial_variance : float
        Diagonal of the initial covariance.
    commands_once : bool
        Condition on each command once, when it arrives (the window's older entries are left
        out as missing): the exact likelihood of the data under the SSHC's own state-space model
        with independent command noise (what :func:`~sshc.diagnostics.simulate.simulate_model`
        draws). False conditions on the whole command window each step, as the controller does.
    aligned : bool
        With ``commands_once``, run the time-aligned model instead (:func:`aligned_model`:
        ``d_f = d_c = 0``, the commands delayed by ``d_f + d_c`` samples; the first ``d_f + d_c``
        steps have no command rows). It is several times faster, and it is a different model:
        the SSHC's ``Q`` puts ``Q_v`` on every velocity slot, so the slot the position integrates
        carries ``(L - 1) Q_v`` of white noise more than the newest one, which the aligned model
        can only explain as ``dt^2 (L - 1) Q_v`` more ``Q_p``.
    keep_standardised : bool
        Keep the ``(T, B, m)`` standardised innovations (for whiteness); off for likelihoods.
    kernel : str or Kernel

    Returns
    -------
    InnovationRecord
    """
    sets = (params,) if isinstance(params, SSHCParams) else tuple(params)
    if commands_once and aligned:
        lag = sets[0].d_f + sets[0].d_c
        sets = tuple(aligned_model(p) for p in sets)
        commands = aligned_commands(commands, lag)
    plan = filter_plan(sets)
    n_joints, m = plan.n_joints, plan.n_controls
    fb = _as_batch("feedback", feedback, n_joints)
    cmd = _as_batch("commands", commands, m)
    if fb.shape[:2] != cmd.shape[:2]:
        raise ValueError(
            f"commands: {cmd.shape[0]} steps of {cmd.shape[1]} sessions, feedback has {fb.shape[:2]}"
        )
    t, n_sessions = fb.shape[:2]
    k_sets = len(plan.params)
    b = k_sets * n_sessions
    if initial_position is None:
        start = np.tile(plan.synergy.control_box.clip(np.zeros(m)), (n_sessions, 1))
    else:
        start = np.broadcast_to(np.asarray(initial_position, dtype=np.float64), (n_sessions, m))
    kern = get_kernel(kernel)
    state: FilterState = initial_filter_state(
        plan,
        np.tile(start, (k_sets, 1)),
        member_params=np.repeat(np.arange(k_sets), n_sessions),
        position_variance=initial_variance,
        velocity_variance=initial_variance,
        share=plan.affine is not None,
    )
    fields = {name: np.empty((t, b)) for name in ("nis_feedback", "nis_commands", "nis", "log_det")}
    dof_f = np.empty((t, b), dtype=np.intp)
    dof_c = np.empty((t, b), dtype=np.intp)
    standardised = np.empty((t, b, plan.n_meas)) if keep_standardised else None
    reps = (k_sets, 1)
    once = commands_once and not aligned
    for k in range(t):
        if once:
            state = state._replace(commands=np.full_like(state.commands, np.nan))
        fb_k = np.tile(fb[k], reps)
        valid = np.isfinite(fb_k)
        rows = None if valid.all() else valid
        predicted = predict_step(kern, plan, state, np.tile(cmd[k], reps))
        fb_used = fb_k if rows is None else np.where(valid, fb_k, 0.0)
        predicted, posterior = condition_step(kern, plan, predicted, fb_used, rows, nis=False)
        step = step_innovations(plan, predicted, fb_used, rows, blocks=keep_standardised)
        state = finish_step(plan, predicted, posterior)
        fields["nis_feedback"][k] = step.nis_feedback
        fields["nis_commands"][k] = step.nis_commands
        fields["nis"][k] = step.nis
        fields["log_det"][k] = step.log_det
        dof_f[k], dof_c[k] = step.dof_feedback, step.dof_commands
        if standardised is not None:
            standardised[k] = step.standardised
    return InnovationRecord(
        standardised,
        fields["nis_feedback"],
        fields["nis_commands"],
        fields["nis"],
        dof_f,
        dof_c,
        fields["log_det"],
    )
