"""Pure EKF functions of the SSHC (paper Eq. 10-19), dense reference implementation.

Every function takes immutable inputs and returns new arrays; nothing is modified in place.
Shapes: state ``x`` ``(n,)``, covariance ``P`` ``(n, n)``, measurement ``z`` ``(m,)``,
command window ``(L, M)`` oldest first (see :mod:`sshc.estimation.model`).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from scipy.linalg import cho_factor, cho_solve

from sshc._validate import FloatArray
from sshc.estimation.model import SSHCParams

__all__ = [
    "GaussianState",
    "SSHCState",
    "build_measurement",
    "condition_on",
    "initial_state",
    "joint_command",
    "measurement_model",
    "output_position",
    "position_jacobian",
    "predict",
    "sshc_step",
    "update",
]


class GaussianState(NamedTuple):
    """Mean ``x`` ``(n,)`` and covariance ``P`` ``(n, n)`` of the filter."""

    x: FloatArray
    P: FloatArray


class SSHCState(NamedTuple):
    """Everything the SSHC carries from one step to the next.

    Attributes
    ----------
    belief : GaussianState
        Posterior ``x_{k-1|k-1}``, ``P_{k-1|k-1}``.
    commands : ndarray, shape (L, M)
        The last L command velocities, oldest first: row j is ``v_c[k-1-d_f-d_c+j]``.
    """

    belief: GaussianState
    commands: FloatArray


def initial_state(
    params: SSHCParams,
    position: FloatArray,
    *,
    position_variance: float = 1e-4,
    velocity_variance: float = 1e-4,
) -> SSHCState:
    """A state at rest at control-space ``position`` ``(M,)`` with a diagonal covariance."""
    m, n_slots = params.n_controls, params.n_slots
    x = np.zeros(params.n_state)
    x[:m] = position
    diag = np.concatenate([np.full(m, position_variance), np.full(m * n_slots, velocity_variance)])
    return SSHCState(GaussianState(x, np.diag(diag)), np.zeros((n_slots, m)))


def predict(params: SSHCParams, belief: GaussianState, q_p_scale: float = 1.0) -> GaussianState:
    """Prediction, Eq. 10-11: ``x = F x``, ``P = F P F^T + Q_k``.

    ``Q_k`` is ``Q`` with its position block ``Q_p`` multiplied by ``q_p_scale`` (1 for the
    paper's fixed ``Q``).
    """
    f = params.F
    p = f @ belief.P @ f.T + params.Q
    if q_p_scale != 1.0:
        m = params.n_controls
        p[:m, :m] += (q_p_scale - 1.0) * params.q_p
    return GaussianState(f @ belief.x, 0.5 * (p + p.T))


def measurement_model(params: SSHCParams, x: FloatArray) -> tuple[FloatArray, FloatArray]:
    """``h(x)`` (Eq. 17) and its Jacobian ``H = dh/dx``, shapes ``(m,)`` and ``(m, n)``.

    ``h`` is nonlinear only through ``G(p)``: the p block of H is G's Jacobian (analytic if the map
    has one, else forward differences), the velocity rows are an identity.
    """
    g = params.synergy
    m, n_joints = params.n_controls, params.n_joints
    p = x[:m]
    g_p = np.asarray(g(p), dtype=np.float64)
    jac = position_jacobian(params, p)
    h = np.concatenate([g_p, x[m:]])
    big_h = np.zeros((params.n_measurement, params.n_state))
    big_h[:n_joints, :m] = jac
    big_h[n_joints:, m:] = np.eye(params.n_state - m)
    return h, big_h


def update(params: SSHCParams, prior: GaussianState, z: FloatArray) -> GaussianState:
    """Measurement update, Eq. 12-16: :func:`condition_on` the innovation ``z - h(x)``."""
    h, big_h = measurement_model(params, prior.x)
    return condition_on(params, prior, z - h, big_h)  # Eq. 12


def condition_on(
    params: SSHCParams, prior: GaussianState, innovation: FloatArray, big_h: FloatArray
) -> GaussianState:
    """Eq. 13-16 with a Cholesky solve and the Joseph form, given the innovation and H.

    ``K = P H^T S^{-1}`` is obtained as ``cho_solve(S, H P)^T`` (S and P are symmetric); the
    covariance is ``(I - K H) P (I - K H)^T + K R K^T``, then symmetrised.
    """
    ph_t = prior.P @ big_h.T
    s = big_h @ ph_t + params.R  # Eq. 13
    gain = cho_solve(cho_factor(s, lower=True, check_finite=False), ph_t.T, check_finite=False).T  # Eq. 14
    x = prior.x + gain @ innovation  # Eq. 15
    i_kh = np.eye(params.n_state) - gain @ big_h
    p = i_kh @ prior.P @ i_kh.T + gain @ params.R @ gain.T  # Eq. 16, Joseph form
    return GaussianState(x, 0.5 * (p + p.T))


def output_position(params: SSHCParams, x: FloatArray) -> FloatArray:
    """Eq. 19: ``p[k+d_c+1] = p[k-d_f] + dt * sum of all velocity slots``, shape ``(M,)``.

    Clipped to the control box when ``params.constrain_to_box``.
    """
    m = params.n_controls
    p = x[:m] + params.dt * x[m:].reshape(params.n_slots, m).sum(axis=0)
    return params.synergy.control_box.clip(p) if params.constrain_to_box else p


def joint_command(params: SSHCParams, x: FloatArray) -> FloatArray:
    """Eq. 18: ``p'_c = G(p[k+d_c+1])``, shape ``(N,)``, clipped to the joint limits if asked."""
    q = np.asarray(params.synergy(output_position(params, x)), dtype=np.float64)
    return params.synergy.joint_limits.clip(q) if params.clip_output else q


def build_measurement(feedback: FloatArray, commands: FloatArray) -> FloatArray:
    """Stack ``z = [p'_f[k], v_c[k-d_f-d_c], ..., v_c[k]]`` (Eq. 9), shape ``(N + L M,)``."""
    return np.concatenate([feedback, commands.ravel()])


def sshc_step(
    params: SSHCParams, state: SSHCState, feedback: FloatArray, command: FloatArray
) -> tuple[SSHCState, FloatArray]:
    """One control step at time k: shift in ``v_c[k]``, predict, update, emit ``p'_c[k]``.

    The paper's filter on one member, written densely: the textbook reference that the kernels of
    :mod:`sshc.estimation.kernels` are checked against.

    Parameters
    ----------
    params : SSHCParams
    state : SSHCState
        State after step k-1.
    feedback : ndarray, shape (N,)
        ``p'_f[k]``, the joint feedback received at k.
    command : ndarray, shape (M,)
        ``v_c[k]``, the user's command velocity at k.

    Returns
    -------
    (SSHCState, ndarray of shape (N,))
        The state after step k and the joint command ``p'_c[k]``.
    """
    commands = np.concatenate([state.commands[1:], command[None, :]])
    prior = predict(params, state.belief)
    posterior = _constrain(params, update(params, prior, build_measurement(feedback, commands)))
    return SSHCState(posterior, commands), joint_command(params, posterior.x)


def _constrain(params: SSHCParams, belief: GaussianState) -> GaussianState:
    """Project the position estimate onto the control box (covariance unchanged)."""
    if not params.constrain_to_box:
        return belief
    m = params.n_controls
    box = params.synergy.control_box
    p = belief.x[:m]
    if box.contains(p):
        return belief
    x = belief.x.copy()
    x[:m] = box.clip(p)
    return GaussianState(x, belief.P)


def position_jacobian(params: SSHCParams, p: FloatArray) -> FloatArray:
    """``dG/dp`` at ``p``, shape ``(N, M)``, as the map gives it (:meth:`SynergyMap.jacobian`)."""
    return np.asarray(params.synergy.jacobian(p), dtype=np.float64)
