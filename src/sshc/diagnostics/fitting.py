"""Fitting the SSHC's noise (``Q_p``, ``Q_v``, ``R_f``, ``R_c``) to recorded sessions by Newton's method.

The estimate maximises the log-likelihood of :mod:`sshc.diagnostics.noise_likelihood` over the
four log-factors: each iteration evaluates a design of up to 21 points around the current one in
one batch (a central-difference gradient and Hessian) and takes a bounded Newton step; standard
errors come from the observed information and the delta method. Several sessions are fitted
pooled (each session's estimate one Newton step from the pooled point) or each on its own.
By default each command is conditioned on once (``commands_once``, the exact likelihood);
``commands_once=False`` fits the controller's own filter, which conditions on every command
``L`` times, a quasi-likelihood.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

import numpy as np

from sshc._validate import FloatArray
from sshc.diagnostics.noise_likelihood import (
    NOISE_NAMES,
    SeparateLikelihood,
    noise_log_likelihood,
    scaled_noise,
)
from sshc.estimation.model import SSHCParams

__all__ = ["NOISE_NAMES", "NoiseFit", "fit_noise", "noise_log_likelihood", "scaled_noise"]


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
        likelihood = SeparateLikelihood(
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


def _fit_separately(
    likelihood: SeparateLikelihood,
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
