"""Sessions drawn from the SSHC's own state-space model, for checking diagnostics and noise fits.

The state ``x = [p[k-d_f], v[k-d_f], ..., v[k+d_c]]`` evolves as ``x_k = F x_{k-1} + w_k``,
``w ~ N(0, Q)`` (Eq. 4-6, 17); the feedback is ``G(p[k-d_f]) + e_f``, ``e_f ~ N(0, R_f)``
(Eq. 7), and the command ``v_c[k] = v[k+d_c] + eps``, ``eps ~ N(0, R_c)`` (Eq. 8): each command
carries its own noise once. This is exactly the model whose likelihood
:func:`~sshc.diagnostics.fitting.fit_noise` maximises (with ``commands_once``).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike

from sshc._validate import FloatArray
from sshc.estimation.model import SSHCParams

__all__ = ["SimulatedSession", "simulate_model"]


class SimulatedSession(NamedTuple):
    """``feedback`` ``(T, S, N)``, ``commands`` ``(T, S, M)``, true ``states`` ``(T, S, n)``."""

    feedback: FloatArray
    commands: FloatArray
    states: FloatArray


def simulate_model(
    params: SSHCParams,
    steps: int,
    *,
    seed: int | np.random.Generator,
    sessions: int = 1,
    start_position: ArrayLike | None = None,
    initial_variance: float = 1e-4,
) -> SimulatedSession:
    """``sessions`` independent sessions of ``steps`` samples of the model of ``params``.

    The state before the first step is ``N([p0, 0], initial_variance I)``, the prior that
    :func:`~sshc.diagnostics.innovations.filter_innovations` starts from with
    ``initial_position=p0`` (default: the box's clip of 0). Same seed, same sessions.
    """
    if isinstance(steps, bool) or not isinstance(steps, (int, np.integer)) or steps < 1:
        raise ValueError(f"steps: must be an integer >= 1, got {steps!r}")
    if isinstance(sessions, bool) or not isinstance(sessions, (int, np.integer)) or sessions < 1:
        raise ValueError(f"sessions: must be an integer >= 1, got {sessions!r}")
    rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
    g = params.synergy
    m, n_joints, n = params.n_controls, params.n_joints, params.n_state
    p0 = g.control_box.clip(np.zeros(m)) if start_position is None else np.asarray(start_position, float)
    if p0.shape != (m,):
        raise ValueError(f"start_position: expected shape ({m},), got {p0.shape}")
    chol_q = np.linalg.cholesky(params.Q)
    chol_rf = np.linalg.cholesky(params.r_f)
    chol_rc = np.linalg.cholesky(params.r_c)
    x = np.zeros((sessions, n))
    x[:, :m] = p0
    x += np.sqrt(initial_variance) * rng.standard_normal((sessions, n))
    states = np.empty((steps, sessions, n))
    for k in range(steps):
        x = x @ params.F.T + rng.standard_normal((sessions, n)) @ chol_q.T
        states[k] = x
    noise_f = rng.standard_normal((steps, sessions, n_joints)) @ chol_rf.T
    noise_c = rng.standard_normal((steps, sessions, m)) @ chol_rc.T
    p = states[:, :, :m].reshape(-1, m)
    feedback = np.asarray(g.evaluate_batch(p), dtype=np.float64).reshape(steps, sessions, n_joints) + noise_f
    commands = states[:, :, n - m :] + noise_c
    return SimulatedSession(feedback, commands, states)
