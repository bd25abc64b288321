"""Fitting the SSHC's noise (``Q_p``, ``Q_v``, ``R_f``, ``R_c``) to recorded sessions.

The estimate maximises the innovation (prediction-error) log-likelihood of the filter alone,
``sum_k log N(e_k; 0, S_k)`` (:mod:`sshc.diagnostics.innovations`), over the logarithms of four
factors on a template's matrices: ``Q_p = a_p Q_p0``, ``Q_v = a_v Q_v0``, ``R_f = a_f R_f0``,
``R_c = a_c R_c0`` (the template fixes their shapes, e.g. the joint-isotropic ``Q_p`` of
:func:`~sshc.estimation.defaults.default_params`). Each iteration runs the one filter once over
a design of 21 parameter sets around the current point (a central-difference gradient and
Hessian of the log-likelihood, all sets and all sessions in one batch) and takes a Newton step,
at most ``max_step`` in each log-factor. Standard errors come from the observed information (the
Hessian of the negative log-likelihood in log-factors) and the delta method.

With several sessions the Newton iteration runs on their summed log-likelihood (the pooled
estimate), and each session's own estimate is one Newton step from the pooled point on its own
gradient and Hessian there (the one-step estimator, asymptotically the session's maximum
likelihood estimate); with one session it is that session's maximum likelihood estimate.

By default each command is conditioned on once (``commands_once``): the exact likelihood of
the data under the state-space model with independent command noise (what
:func:`~sshc.diagnostics.simulate.simulate_model` draws). The controller itself conditions on
every command ``L`` times as it moves through the window; ``commands_once=False`` fits that
filter's quasi-likelihood instead.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from typing import NamedTuple

import numpy as np

from sshc._validate import FloatArray
from sshc.diagnostics.innovations import _as_batch, filter_innovations
from sshc.diagnostics.likelihood import affine_log_likelihood, supports_affine_likelihood
from sshc.estimation.model import SSHCParams
from sshc.estimation.plan import filter_plan

__all__ = ["NOISE_NAMES", "NoiseFit", "fit_noise", "noise_log_likelihood", "scaled_noise"]

#: The fitted noise matrices, in the order of the log-factors.
NOISE_NAMES: tuple[str, ...] = ("q_p", "q_v", "r_f", "r_c")


def scaled_noise(template: SSHCParams, log_scale: Sequence[float] | FloatArray) -> SSHCParams:
    """``template`` with ``Q_p, Q_v, R_f, R_c`` multiplied by ``exp(log_scale)`` (4,)."""
    factors = np.exp(np.asarray(log_scale, dtype=np.float64))
    if factors.shape != (4,):
        raise ValueError(f"log_scale: expected 4 values for {NOISE_NAMES}, got shape {factors.shape}")
    return dataclasses.replace(
        template,
        **{name: getattr(template, name) * float(f) for name, f in zip(NOISE_NAMES, factors, strict=True)},
    )


def noise_log_likelihood(
    template: SSHCParams,
    log_scales: FloatArray,
    feedback: FloatArray,
    commands: FloatArray,
    *,
    initial_position: FloatArray | None = None,
    initial_variance: float = 1e-4,
    commands_once: bool = True,
    aligned: bool = False,
) -> FloatArray:
    """The innovation log-likelihood of each session at each of K points, shape (K, S).

    ``log_scales`` ``(K, 4)``; ``feedback`` ``(T, N)`` or ``(T, S, N)``, ``commands`` likewise;
    the filter starts at rest at ``initial_position`` with ``initial_variance`` times I.
    The exact likelihood of an affine map without the box on complete data is computed by
    :func:`~sshc.diagnostics.likelihood.affine_log_likelihood` (the same numbers to rounding).
    """
    points = np.atleast_2d(np.asarray(log_scales, dtype=np.float64))
    sets = [scaled_noise(template, row) for row in points]
    if commands_once and not aligned:
        plan = filter_plan(sets)
        fb = _as_batch("feedback", feedback, plan.n_joints)
        cmd = _as_batch("commands", commands, plan.n_controls)
        if fb.shape[:2] == cmd.shape[:2] and supports_affine_likelihood(plan, fb, cmd):
            n_sessions, m = fb.shape[1], plan.n_controls
            if initial_position is None:
                start = np.tile(plan.control_box.clip(np.zeros(m)), (n_sessions, 1))
            else:
                start = np.broadcast_to(np.asarray(initial_position, dtype=np.float64), (n_sessions, m))
            return affine_log_likelihood(sets, fb, cmd, start, initial_variance=initial_variance)
    record = filter_innovations(
        sets,
        feedback,
        commands,
        initial_position=initial_position,
        initial_variance=initial_variance,
        commands_once=commands_once,
        aligned=aligned,
        keep_standardised=False,
    )
    return record.log_likelihood.reshape(len(sets), -1)


class NoiseFit(NamedTuple):
    """A fitted noise model of one session.

    The fields:

    params : SSHCParams
        The template with the fitted noise.
    log_scale, log_scale_se : ndarray, shape (4,)
        The log-factors on the template's ``Q_p, Q_v, R_f, R_c`` and their standard errors
        (0 for a factor held fixed).
    covariance : ndarray, shape (4, 4)
        Their covariance (the inverse observed information; zero rows for fixed factors).
    variance, variance_se : dict of str to float
        Each matrix's mean diagonal entry and its standard error (delta method).
    log_likelihood : float
        At the pooled point the step was taken from.
    iterations : int
        Newton passes made.
    converged : bool
        Whether the last step was below the tolerance.
    """

    params: SSHCParams
    log_scale: FloatArray
    log_scale_se: FloatArray
    covariance: FloatArray
    variance: dict[str, float]
    variance_se: dict[str, float]
    log_likelihood: float
    iterations: int
    converged: bool


def _design(free: np.ndarray, h: float) -> FloatArray:
    """Centre, ``+-h e_i`` and ``+-h (e_i + e_j)`` over the free factors, shape (K, 4)."""
    idx = np.flatnonzero(free)
    rows = [np.zeros(4)]
    for sign in (1.0, -1.0):
        for i in idx:
            row = np.zeros(4)
            row[i] = sign * h
            rows.append(row)
    for sign in (1.0, -1.0):
        for a, i in enumerate(idx):
            for j in idx[a + 1 :]:
                row = np.zeros(4)
                row[[i, j]] = sign * h
                rows.append(row)
    return np.array(rows)


def _derivatives(values: FloatArray, free: np.ndarray, h: float) -> tuple[FloatArray, FloatArray]:
    """Gradient (S, d) and Hessian (S, d, d) of ``values`` (K, S) over the design of :func:`_design`."""
    d = int(free.sum())
    f0, plus, minus = values[0], values[1 : 1 + d], values[1 + d : 1 + 2 * d]
    grad = ((plus - minus) / (2.0 * h)).T
    hess = np.empty((values.shape[1], d, d))
    diag = (plus - 2.0 * f0 + minus) / h**2
    pairs = [(i, j) for i in range(d) for j in range(i + 1, d)]
    both_plus = values[1 + 2 * d : 1 + 2 * d + len(pairs)]
    both_minus = values[1 + 2 * d + len(pairs) :]
    for i in range(d):
        hess[:, i, i] = diag[i]
    for p, (i, j) in enumerate(pairs):
        off = (both_plus[p] + both_minus[p] - plus[i] - minus[i] - plus[j] - minus[j] + 2.0 * f0) / (
            2.0 * h**2
        )
        hess[:, i, j] = hess[:, j, i] = off
    return grad, hess


def _newton_step(grad: FloatArray, hess: FloatArray, max_step: float) -> FloatArray:
    """A Newton step on the negative log-likelihood (gradient ``-grad``, Hessian ``-hess``), bounded."""
    info = -0.5 * (hess + hess.T)
    eig = np.linalg.eigvalsh(info)
    shift = 0.0 if eig[0] > 1e-9 * max(abs(eig[-1]), 1.0) else 1e-6 * max(abs(eig[-1]), 1.0) - eig[0]
    chol = np.linalg.cholesky(info + shift * np.eye(info.shape[0]))
    step = np.linalg.solve(chol.T, np.linalg.solve(chol, grad))
    largest = float(np.max(np.abs(step)))
    return step * (max_step / largest) if largest > max_step else step


def fit_noise(
    feedback: FloatArray,
    commands: FloatArray,
    template: SSHCParams,
    *,
    fit: Sequence[str] = NOISE_NAMES,
    start: Sequence[float] | FloatArray | None = None,
    initial_position: FloatArray | None = None,
    initial_variance: float = 1e-4,
    commands_once: bool = True,
    aligned: bool = False,
    separately: bool = False,
    max_iter: int = 30,
    tol: float = 1e-3,
    max_step: float = 1.0,
    h: float = 0.02,
) -> list[NoiseFit]:
    """Fit the noise of ``template`` to one or S sessions (see the module docstring).

    Parameters
    ----------
    feedback : ndarray, shape (T, N) or (T, S, N)
    commands : ndarray, shape (T, M) or (T, S, M)
    template : SSHCParams
        The starting point and the shapes of the matrices (its box and clipping are kept; a
        fit is cleanest with ``constrain_to_box=False`` and ``clip_output=False``).
    fit : sequence of str
        Which of ``q_p, q_v, r_f, r_c`` to fit; the others stay at the template's.
    start : sequence of 4 floats, optional
        The log-factors to start from (default 0: the template).
    initial_position : ndarray, shape (M,) or (S, M), optional
        Where the filter starts (at rest); default the box's clip of 0.
    initial_variance : float
        The diagonal of its initial covariance: the model's own (``simulate_model``'s) by
        default; a start only estimated from the data needs a wide one (``sshc fit-noise``: 1),
        or the fit explains the start's error with more ``Q_p``.
    commands_once : bool
        Condition on each command once (the exact likelihood; see the module docstring).
    aligned : bool
        The faster time-aligned approximation of it
        (:func:`~sshc.diagnostics.innovations.filter_innovations`; it biases ``Q_p``).
    separately : bool
        Fit each session on its own (its own Newton iteration to its own maximum, all sessions'
        designs in one batch) instead of one step from the pooled estimate.
    max_iter, tol, max_step, h : number
        Newton iterations at most; stop when no log-factor moves more than ``tol``; the largest
        step in a log-factor; the finite-difference step in log-factors.

    Returns
    -------
    list of NoiseFit, one per session.
    """
    unknown = [name for name in fit if name not in NOISE_NAMES]
    if unknown or not fit:
        raise ValueError(f"fit: expected a non-empty subset of {NOISE_NAMES}, got {list(fit)}")
    free = np.array([name in fit for name in NOISE_NAMES])
    design = _design(free, h)
    centre = np.zeros(4) if start is None else np.array(start, dtype=np.float64).reshape(4)
    centre[~free] = 0.0
    if separately:
        likelihood = _SeparateLikelihood(
            template,
            feedback,
            commands,
            initial_position,
            initial_variance=initial_variance,
            commands_once=commands_once,
            aligned=aligned,
        )
        return _fit_separately(likelihood, template, free, design, centre, max_iter, tol, max_step, h)
    previous = -np.inf
    last_step: FloatArray | None = None
    converged = False
    iterations = 0
    evaluated: tuple[FloatArray, FloatArray, FloatArray, FloatArray] | None = None
    for iterations in range(1, max_iter + 1):  # noqa: B007
        values = noise_log_likelihood(
            template,
            centre + design,
            feedback,
            commands,
            initial_position=initial_position,
            initial_variance=initial_variance,
            commands_once=commands_once,
            aligned=aligned,
        )
        total = values.sum(axis=1)
        if not np.all(np.isfinite(total)):
            raise ValueError("fit_noise: the log-likelihood is not finite near the template; check the data")
        if total[0] < previous and last_step is not None and np.max(np.abs(last_step)) > tol:
            last_step = 0.5 * last_step  # the last step went too far: go back half way
            centre = centre - last_step
            continue
        grad, hess = _derivatives(values, free, h)
        evaluated = (centre, values[0], grad, hess)  # the point the derivatives belong to
        step = _newton_step(grad.sum(axis=0), hess.sum(axis=0), max_step)
        previous = total[0]
        if np.max(np.abs(step)) < tol:
            converged = True
            break
        full = np.zeros(4)
        full[free] = step
        last_step = full
        centre = centre + full
    if evaluated is None:
        raise ValueError("fit_noise: no Newton step was taken; raise max_iter")
    point, f0, grad, hess = evaluated
    return [
        _session_fit(template, point, free, grad[s], hess[s], float(f0[s]), iterations, converged)
        for s in range(f0.shape[0])
    ]


class _SeparateLikelihood:
    """Each session's log-likelihood at its own K points: ``(S, K, 4)`` log-factors to ``(K, S)``."""

    def __init__(
        self,
        template: SSHCParams,
        feedback: FloatArray,
        commands: FloatArray,
        initial_position: FloatArray | None,
        *,
        initial_variance: float,
        commands_once: bool,
        aligned: bool,
    ) -> None:
        plan = filter_plan(template)
        self.template = template
        self.feedback = _as_batch("feedback", feedback, plan.n_joints)
        self.commands = _as_batch("commands", commands, plan.n_controls)
        if self.feedback.shape[:2] != self.commands.shape[:2]:
            raise ValueError(
                f"commands: {self.commands.shape[:2]} steps and sessions, feedback has "
                f"{self.feedback.shape[:2]}"
            )
        n_sessions, m = self.feedback.shape[1], plan.n_controls
        if initial_position is None:
            self.start = np.tile(plan.control_box.clip(np.zeros(m)), (n_sessions, 1))
        else:
            self.start = np.array(np.broadcast_to(np.asarray(initial_position, float), (n_sessions, m)))
        self.fast = (
            commands_once and not aligned and supports_affine_likelihood(plan, self.feedback, self.commands)
        )
        self.commands_once, self.aligned = commands_once, aligned
        self.initial_variance = initial_variance

    def __call__(self, points: FloatArray) -> FloatArray:
        n_sessions, k_points = points.shape[:2]
        if self.fast:
            sets = [scaled_noise(self.template, row) for row in points.reshape(-1, 4)]
            index = np.repeat(np.arange(n_sessions), k_points)
            values = affine_log_likelihood(
                sets,
                self.feedback,
                self.commands,
                self.start,
                initial_variance=self.initial_variance,
                sessions=index,
            )
            return values.reshape(n_sessions, k_points).T
        return np.stack(
            [
                noise_log_likelihood(
                    self.template,
                    points[s],
                    self.feedback[:, s],
                    self.commands[:, s],
                    initial_position=self.start[s],
                    initial_variance=self.initial_variance,
                    commands_once=self.commands_once,
                    aligned=self.aligned,
                )[:, 0]
                for s in range(n_sessions)
            ],
            axis=1,
        )


def _fit_separately(
    likelihood: _SeparateLikelihood,
    template: SSHCParams,
    free: np.ndarray,
    design: FloatArray,
    start: FloatArray,
    max_iter: int,
    tol: float,
    max_step: float,
    h: float,
) -> list[NoiseFit]:
    """The Newton iteration of :func:`fit_noise` for every session at its own point at once."""
    n_sessions = likelihood.feedback.shape[1]
    centre = np.tile(start, (n_sessions, 1))
    previous = np.full(n_sessions, -np.inf)
    last_step = np.zeros((n_sessions, 4))
    done = np.zeros(n_sessions, dtype=bool)
    point, f0 = centre.copy(), np.zeros(n_sessions)
    grad = np.zeros((n_sessions, int(free.sum())))
    hess = np.zeros((n_sessions, grad.shape[1], grad.shape[1]))
    evaluated = np.zeros(n_sessions, dtype=bool)
    iterations = np.zeros(n_sessions, dtype=np.intp)
    for _ in range(max_iter):
        if done.all():
            break
        values = likelihood(centre[:, None, :] + design[None])  # (K, S)
        if not np.all(np.isfinite(values[0][~done])):
            raise ValueError("fit_noise: the log-likelihood is not finite near the template; check the data")
        g_all, h_all = _derivatives(values, free, h)
        for s in np.flatnonzero(~done):
            iterations[s] += 1
            if values[0, s] < previous[s] and np.max(np.abs(last_step[s])) > tol:
                last_step[s] *= 0.5  # the last step went too far: go back half way
                centre[s] -= last_step[s]
                continue
            point[s], f0[s], grad[s], hess[s], evaluated[s] = (
                centre[s],
                values[0, s],
                g_all[s],
                h_all[s],
                True,
            )
            step = _newton_step(g_all[s], h_all[s], max_step)
            previous[s] = values[0, s]
            if np.max(np.abs(step)) < tol:
                done[s] = True
                continue
            last_step[s] = 0.0
            last_step[s, free] = step
            centre[s] += last_step[s]
    if not evaluated.all():
        raise ValueError("fit_noise: no Newton step was taken; raise max_iter")
    return [
        _session_fit(
            template, point[s], free, grad[s], hess[s], float(f0[s]), int(iterations[s]), bool(done[s])
        )
        for s in range(n_sessions)
    ]


def _session_fit(
    template: SSHCParams,
    centre: FloatArray,
    free: np.ndarray,
    grad: FloatArray,
    hess: FloatArray,
    log_likelihood: float,
    iterations: int,
    converged: bool,
) -> NoiseFit:
    info = -0.5 * (hess + hess.T)
    theta = centre.copy()
    try:
        chol = np.linalg.cholesky(info)  # a maximum has a positive definite information
    except np.linalg.LinAlgError:  # this session alone does not determine every factor
        cov_free = np.full(info.shape, np.nan)
    else:
        cov_free = np.linalg.solve(chol.T, np.linalg.solve(chol, np.eye(info.shape[0])))
        theta[free] += cov_free @ grad
    cov = np.zeros((4, 4))
    cov[np.ix_(free, free)] = 0.5 * (cov_free + cov_free.T)
    se = np.sqrt(np.diag(cov))
    params = scaled_noise(template, theta)
    variance = {name: float(np.mean(np.diag(getattr(params, name)))) for name in NOISE_NAMES}
    variance_se = {name: variance[name] * float(se[i]) for i, name in enumerate(NOISE_NAMES)}
    return NoiseFit(params, theta, se, cov, variance, variance_se, log_likelihood, iterations, converged)
