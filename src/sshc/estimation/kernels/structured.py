"""The structured kernel (numpy, the default): Eq. 10-16 using the model's structure.

Two forms of the update, chosen per covariance group (or member):

* **Reduced** (an affine map whose ``W`` determines p on the group's valid joints, every command
  row present). The feedback's likelihood in p is, up to a factor free of the state, that of its
  generalised-least-squares estimate ``y = T p'_f - T q0`` with covariance ``R_y``
  (:class:`~sshc.estimation.plan.FeedbackReduction`), so ``[y, command window]`` measures every
  state coordinate once: ``H = I``, ``S = P + R'`` of size n instead of ``m = N + M L``. With
  ``S = L L^T``, ``Y = L^-1 R'`` and ``w = L^-1 (z - x)``: ``P+ = R' - Y^T Y`` and
  ``x+ = z - Y^T w = z - R' S^-1 (z - x)`` (equal to ``P - P S^-1 P`` and
  ``x + P S^-1 (z - x)`` since ``P = S - R'``).
  ``P+`` is the Schur complement of ``S`` in the joint covariance of the innovation and the
  measurement noise: backward stable, exactly symmetric (``Y^T Y`` is one symmetric product).
  For one member of a map that is not affine (every row present, ``R_f`` diagonal), the same
  reduction is made at the linearisation, per step
  (:func:`~sshc.estimation.kernels.reduced.linearised_single`).
* **General** (any map, missing rows): ``H = blockdiag(J, I)`` is never formed; ``P H^T`` is
  ``[P[:, :M] J^T, P[:, M:]]``. Missing rows are decoupled (their rows of ``S`` become unit rows,
  their innovation and gain columns zero), which is exactly dropping them, so groups with
  different masks stack. ``P+ = P - A^T A`` with ``A = L^-1 H P``, symmetrised.

The factor memo: with one covariance group (a single controller, or Monte Carlo trials sharing
one covariance) the covariance recursion of a fixed-noise affine model does not depend on the
data and settles, bit for bit, on a fixed point or a short cycle of rounding. The plan's memo maps
the previous covariance's bytes (and the step's noise factor and masks) to the predicted
covariance and the reduced update's ``P+`` and mean map ``R' S^-1``; a hit skips forming and
factoring ``S`` and computes the means with the same calls on the same numbers, so the result is identical
bit for bit (tested).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from sshc._validate import FloatArray
from sshc.estimation.kernels.base import (
    FeedbackPrecision,
    FusedStep,
    Linearisation,
    Measurement,
    Posterior,
    Prior,
)
from sshc.estimation.kernels.fused_held import fused_held_step
from sshc.estimation.kernels.reduced import (
    cholesky_lower,
    group_reduction,
    inverse_lower,
    linearised_single,
    reduced_factors,
    reduced_single,
    reduced_stack,
)
from sshc.estimation.kernels.reduced import feedback_nis as reduced_feedback_nis
from sshc.estimation.layout import FilterState
from sshc.estimation.plan import FilterPlan

__all__ = ["MEMO_SIZE", "StructuredKernel"]

#: Predicted covariances kept by the factor memo (a cycle of rounding visits a few; a rest model
#: and a moving one add a few more).
MEMO_SIZE = 16


def _memo_entry(plan: FilterPlan, p: FloatArray, k: int, scale: float, key: Any) -> Any:
    """The memo's entry for a previous covariance ``p`` (n, n) of parameter set ``k`` with ``Q_p``
    scaled by ``scale``: the predicted covariance (1, n, n), read-only, and its factors (none yet)."""
    prior = plan.transition @ p @ plan.transition_t + plan.q[k]
    if scale != 1.0:
        m = plan.n_controls
        prior[:m, :m] += (scale - 1.0) * plan.q_p[k]
    prior = prior[None]
    prior.flags.writeable = False
    entry: tuple[FloatArray, dict[int, Any]] = (prior, {})
    if len(plan.memo) >= MEMO_SIZE:
        plan.memo.pop(next(iter(plan.memo)))
    plan.memo[key] = entry
    return entry


class StructuredKernel:
    """Eq. 10-16 with the SSHC's structure (see the module docstring); supports everything."""

    name = "structured"
    supports = frozenset(
        {"nonlinear_map", "shared_layout", "missing_feedback", "missing_commands", "noise_scaling"}
    )

    def predict(self, plan: FilterPlan, state: FilterState, q_scale: FloatArray | None) -> Prior:
        x = state.x @ plan.transition_t
        f, f_t, m = plan.transition, plan.transition_t, plan.n_controls
        if state.P.shape[0] == 1:
            k = int(state.group_param[0])
            scale = 1.0 if q_scale is None else float(q_scale[0])
            key = (state.P.tobytes(), k, scale)
            entry = plan.memo.get(key)
            if entry is None:
                entry = _memo_entry(plan, state.P[0], k, scale, key)
            return Prior(x, entry[0], entry)
        p = f @ state.P @ f_t
        p += plan.q[state.group_param]
        if q_scale is not None:
            p[:, :m, :m] += (q_scale - 1.0)[:, None, None] * plan.q_p[state.group_param]
        return Prior(x, p)

    def condition_on(
        self,
        plan: FilterPlan,
        state: FilterState,
        prior: Prior,
        measurement: Measurement,
        linearisation: Linearisation | None,
    ) -> Posterior:
        n_groups = prior.P.shape[0]
        plain_noise = linearisation is None and measurement.r_scale is None
        if n_groups == 1 and prior.token is not None and plain_noise:
            # Rows whose general factors the memo holds for this covariance (so no reduction).
            valid = _valid_rows(plan, measurement, 0)
            factors = prior.token[1].get(("general", int(state.group_param[0]), valid.tobytes()))
            if factors is not None:
                x, p, nis, precision = self._general(
                    plan, state, prior, measurement, None, _ONE_GROUP, None, (valid, factors)
                )
                return Posterior(x, p, nis, precision if measurement.feedback_valid is None else None)
        reductions = [group_reduction(plan, state, measurement, g) for g in range(n_groups)]
        if n_groups == 1 and reductions[0] is not None:
            return reduced_single(plan, prior, measurement, reductions[0])
        if n_groups == 1 and linearisation is not None and prior.x.shape[0] == 1:
            posterior = linearised_single(plan, state, prior, measurement, linearisation)
            if posterior is not None:
                return posterior
        x_post = np.empty_like(prior.x)
        p_post = np.empty_like(prior.P)
        nis = np.empty(prior.x.shape[0])
        classes: dict[Any, list[int]] = {}
        for g, red in enumerate(reductions):
            classes.setdefault(id(red) if red is not None else None, []).append(g)
        for key, groups in classes.items():
            gs = np.array(groups, dtype=np.intp)
            members = np.flatnonzero(np.isin(state.group, gs)) if len(groups) < n_groups else None
            red = reductions[groups[0]] if key is not None else None
            out: tuple[FloatArray, FloatArray, FloatArray, FeedbackPrecision | None]
            if red is not None:
                out = (*reduced_stack(plan, state, prior, measurement, red, gs, members), None)
            else:
                out = self._general(plan, state, prior, measurement, linearisation, gs, members)
            rows = slice(None) if members is None else members
            x_post[rows], nis[rows] = out[0], out[2]
            p_post[gs] = out[1]
        plain = measurement.feedback_valid is None and measurement.r_scale is None
        precision = out[3] if len(classes) == 1 and plain else None
        return Posterior(x_post, p_post, nis, precision)

    def fused_step(
        self,
        plan: FilterPlan,
        state: FilterState,
        feedback: FloatArray,
        command: FloatArray,
        *,
        nis: bool = False,
    ) -> FusedStep | None:
        """The whole step (Eq. 8-19) for the case that dominates a running controller, or None
        where it does not apply: an affine map, one covariance group, finite windows, every row
        used, no noise scaling, and the memo holding this covariance's factors. The same
        operations in the same order as :func:`~sshc.estimation.filter.predict_step`,
        :func:`~sshc.estimation.filter.condition_step` (with ``nis``) and
        :func:`~sshc.estimation.filter.finish_step` (so the same bits, tested), without the
        per-stage bookkeeping, which at the paper's size costs more than the arithmetic."""
        if state.P.shape[0] != 1 or plan.affine is None:
            return None
        k = int(state.group_param[0])
        red = plan.reduction(k)
        if red is None:
            return None
        windows = np.concatenate((state.commands[:, 1:], command[:, None]), axis=1)
        b, m = windows.shape[0], plan.n_controls
        window = windows.reshape(b, -1)
        if not math.isfinite(window.sum()):
            return None
        key = (state.P.tobytes(), k, 1.0)
        entry: Any = plan.memo.get(key)
        factors = None if entry is None else entry[1].get(id(red))
        if factors is None or factors[0] is not red:
            # Not yet in the memo: the prediction's and the update's factors as predict() and
            # reduced_single() form them (and remember), for a covariance that stays finite.
            try:
                if entry is None:
                    entry = _memo_entry(plan, state.P[0], k, 1.0, key)
                factors = reduced_factors(entry[0], red, entry)
            except np.linalg.LinAlgError:
                return None
            if not math.isfinite(factors[3].sum()):
                return None
        x_prior = state.x @ plan.transition_t
        _, gain_t, whiten_t, p_post = factors
        if nis:  # reduced_z's numbers, written out
            screened = feedback @ red.screen.T
            screened -= red.screen_offset
            z, residual = np.concatenate((screened[:, :m], window), axis=1), screened[:, m:]
            nu = z - x_prior
            x = z - nu @ gain_t
            feedback_nis = reduced_feedback_nis(nu @ whiten_t, residual)
        else:
            z = np.empty_like(x_prior)
            np.subtract(feedback @ red.t_map.T, red.offset, out=z[:, :m])
            z[:, m:] = window
            nu = z - x_prior
            x = z - nu @ gain_t
            feedback_nis = np.zeros(b)
        if plan.box is not None:
            p = x[:, :m]
            np.maximum(p, plan.box[0], out=p)
            np.minimum(p, plan.box[1], out=p)
        new = FilterState(x, p_post, windows, state.group, state.group_param)
        position = x @ plan.output.T
        if plan.box is not None:
            np.maximum(position, plan.box[0], out=position)
            np.minimum(position, plan.box[1], out=position)
        q = position @ plan.affine[1].T
        q += plan.affine[0]
        if plan.limits is not None:
            np.maximum(q, plan.limits[0], out=q)
            np.minimum(q, plan.limits[1], out=q)
        return FusedStep(new, position, q, Prior(x_prior, entry[0], entry), window, feedback_nis)

    #: One member's whole step with the general update from the memo (a held step).
    fused_held_step = staticmethod(fused_held_step)

    # -- the general update ----------------------------------------------------------------
    @staticmethod
    def _general(
        plan: FilterPlan,
        state: FilterState,
        prior: Prior,
        measurement: Measurement,
        linearisation: Linearisation | None,
        groups: Any,
        members: Any,
        known: Any = None,
    ) -> tuple[FloatArray, FloatArray, FloatArray, FeedbackPrecision | None]:
        """Means, covariances, feedback NIS and, for one group, ``S_f^-1`` (see :class:`Posterior`);
        ``known`` is ``(valid rows, the memo's factors for them)`` if the caller has them."""
        m, n_joints, n_meas = plan.n_controls, plan.n_joints, plan.n_meas
        k = len(groups)
        group = state.group if members is None else state.group[members]
        x_prior = prior.x if members is None else prior.x[members]
        b = x_prior.shape[0]
        local = np.zeros(b, dtype=np.intp) if k == 1 else np.searchsorted(groups, group)
        jac: Any = None
        if linearisation is None:
            assert plan.affine is not None
            origin, weights = plan.affine
            value = x_prior[:, :m] @ weights.T + origin
        else:
            if k != b:
                raise ValueError("the general update of a non-affine map needs one covariance per member")
            rows = slice(None) if members is None else members
            value = linearisation.value[rows]
            order = np.argsort(local)  # member of each group, in group order
            jac = linearisation.jacobian[rows][order]
        fb = measurement.feedback if members is None else measurement.feedback[members]
        window = measurement.window if members is None else measurement.window[members]
        nu = np.empty((b, n_meas))
        np.subtract(fb, value, out=nu[:, :n_joints])
        np.subtract(window, x_prior[:, m:], out=nu[:, n_joints:])
        factors: Any = None
        if known is None:
            valid = _valid_rows(plan, measurement, groups)
        else:
            valid, factors = known
        every_row = bool(valid.all())
        if not every_row:
            nu[~valid[local]] = 0.0  # a dropped row has no innovation
        # One group of an affine map with a predicted covariance from the memo: its factors
        # depend on nothing but that covariance and the rows, so they are remembered with it.
        entry: Any = prior.token if k == 1 and linearisation is None and measurement.r_scale is None else None
        if factors is None:
            key = None if entry is None else ("general", int(state.group_param[groups[0]]), valid.tobytes())
            factors = None if key is None else entry[1].get(key)
            if factors is None:
                if jac is None:
                    jac = np.broadcast_to(plan.affine[1], (k, n_joints, m))  # type: ignore[index]
                p = prior.P[groups]
                factors = _general_factors(plan, state, p, jac, measurement, groups, valid, every_row)
                if key is not None:
                    for array in factors:
                        if array is not None:
                            array.flags.writeable = False
                    entry[1][key] = factors
        chol_inv, chol, a, p_post = factors[0], factors[1], factors[2], factors[3]
        whitener = None
        if k == 1:
            u = nu @ chol_inv.T
            x_post: FloatArray = x_prior + u @ a[0]
            whitener = chol_inv[:n_joints, :n_joints]  # L^-1's leading block: S_f leads S
        else:
            u = np.asarray(np.linalg.solve(chol[local], nu[:, :, None])[:, :, 0], dtype=np.float64)
            x_post = x_prior + np.einsum("bmn,bm->bn", a[local], u)
        nis = np.einsum("bi,bi->b", u[:, :n_joints], u[:, :n_joints])
        return x_post, p_post, nis, None if whitener is None else FeedbackPrecision(whitener)


_ONE_GROUP = np.zeros(1, dtype=np.intp)
_ONE_GROUP.flags.writeable = False


def _valid_rows(plan: FilterPlan, measurement: Measurement, groups: Any) -> Any:
    """The measurement rows ``(k, N + L M)`` the groups ``groups`` use (an index or an array)."""
    n_joints = plan.n_joints
    k = 1 if isinstance(groups, int) else len(groups)
    valid = np.ones((k, plan.n_meas), dtype=bool)
    if measurement.feedback_valid is not None:
        valid[:, :n_joints] = measurement.feedback_valid[groups]
    if measurement.window_valid is not None:
        valid[:, n_joints:] = measurement.window_valid[groups]
    return valid


def _general_factors(
    plan: FilterPlan,
    state: FilterState,
    p: FloatArray,
    jac: FloatArray,
    measurement: Measurement,
    groups: Any,
    valid: Any,
    every_row: bool,
) -> tuple[FloatArray | None, FloatArray | None, FloatArray, FloatArray]:
    """The general update's factors for the covariances ``p`` (k, n, n) on the rows ``valid``
    (k, m): ``L^-1`` (one group) or ``L`` (several), ``A = L^-1 H P`` (k, m, n) and ``P+``."""
    m, n_joints, n, n_meas = plan.n_controls, plan.n_joints, plan.n_state, plan.n_meas
    k = p.shape[0]
    ph_t = np.empty((k, n, n_meas))
    ph_t[:, :, :n_joints] = p[:, :, :m] @ np.swapaxes(jac, 1, 2)
    ph_t[:, :, n_joints:] = p[:, :, m:]
    s = np.empty((k, n_meas, n_meas))
    s[:, :n_joints] = jac @ ph_t[:, :m]
    s[:, n_joints:] = ph_t[:, m:]
    r = plan.r[state.group_param[groups]]
    if measurement.r_scale is not None:
        d = np.ones((k, n_meas))
        d[:, :n_joints] = measurement.r_scale[groups]
        r = r * d[:, :, None] * d[:, None, :]
    s += r
    if not every_row:
        # Decoupled rows: a unit row and column in S, no gain, no innovation = dropped rows.
        invalid = ~valid
        s[invalid[:, :, None] | invalid[:, None, :]] = 0.0
        diag = s.reshape(k, -1)[:, :: n_meas + 1]
        diag[invalid] = 1.0
        ph_t[np.broadcast_to(invalid[:, None, :], ph_t.shape)] = 0.0
    chol_inv = chol = None
    if k == 1:  # one factor: LAPACK directly, and L^-1 once for the gain and the innovations
        chol_inv = inverse_lower(cholesky_lower(s[0]))
        a = (chol_inv @ ph_t[0].T)[None]  # L^-1 H P, (1, m, n)
    else:
        chol = np.linalg.cholesky(s)
        a = np.linalg.solve(chol, np.swapaxes(ph_t, 1, 2))  # L^-1 H P, (k, m, n)
    post = p - np.swapaxes(a, 1, 2) @ a
    p_post = 0.5 * (post + np.swapaxes(post, 1, 2))
    return chol_inv, chol, a, p_post
