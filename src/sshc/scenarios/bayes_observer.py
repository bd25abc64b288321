"""A second reference for the release scenarios: a Bayesian observer told everything but the object.

:class:`~sshc.scenarios.oracle.ContactOracle` is told where the object is, so its release latency
is the plant's own share. :class:`BayesContactObserver` is told everything *except* where the object
is: the plant's servo (the box-car), its feedback delay and noise, which joints the object will
stop, and that it stops them where the closing path puts them at one unknown path fraction
``s_c``. From the feedback it keeps the exact posterior of ``s_c`` on a grid (uniform prior), and
integrates the command (Eq. 2) like the integrator, with two rules:

- while closing, the position's path coordinate never passes the posterior's ``hold_quantile``
  (0.95 by default: with that probability the command still presses on the object, so the hand
  holds it);
- when the command along the path turns from closing to opening, the position restarts from the
  posterior's ``restart_quantile`` (the median by default), the best guess of where the hand is.

Its latency is what a controller that must find the object from noisy feedback can reach when it
knows the stall structure exactly; the gap between it and a controller shows what estimation
leaves on the table, the gap between it and the oracle what the noise itself costs. It is a
reference, not a controller to use: it knows the scenario's object model and path.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike

from sshc._validate import FloatArray, as_vector
from sshc.controllers.base import checked_inputs, start_position
from sshc.scenarios.oracle import pulled_onto_contact
from sshc.synergy.base import SynergyMap

__all__ = ["BayesContactObserver"]


class BayesContactObserver:
    """Eq. 2 integration held at the posterior of an unknown contact along the closing path.

    Parameters
    ----------
    synergy : SynergyMap
        ``G`` (its control box clips the position; its joint limits clip the joint angles).
    path_origin, path_velocity : array_like, shape (M,)
        The closing path ``p(s) = path_origin + s path_velocity``; ``path_velocity`` nonzero.
    stopped_joints : sequence of int
        The joints the object stops, each at ``G(p(s_c))``; their feedback is the evidence.
    closing_direction : array_like, shape (N,)
        +1 where closing increases a joint's angle, -1 where it decreases it (as the plant's).
    noise_sd : float
        The feedback noise standard deviation (the plant's).
    grid : array_like, shape (S,)
        Candidate path fractions ``s_c``, increasing (the uniform prior's support).
    hold_quantile, restart_quantile : float
        Posterior quantiles in (0, 1) for the two rules above.
    boxcar : int
        The plant's box-car length, samples. The feedback is taken to be one sample late.
    dt : float
        Sample period, s.
    """

    name = "bayes_observer"

    def __init__(
        self,
        synergy: SynergyMap,
        path_origin: ArrayLike,
        path_velocity: ArrayLike,
        stopped_joints: Sequence[int],
        closing_direction: ArrayLike,
        noise_sd: float,
        grid: ArrayLike,
        *,
        hold_quantile: float = 0.95,
        restart_quantile: float = 0.5,
        boxcar: int = 7,
        dt: float = 0.02,
    ) -> None:
        m, n = synergy.n_controls, synergy.n_joints
        self.synergy = synergy
        self.dt = float(dt)
        self._origin = as_vector("path_origin", path_origin, m)
        self._direction = as_vector("path_velocity", path_velocity, m)
        if not np.any(self._direction):
            raise ValueError("path_velocity: must be nonzero")
        self._joints = [int(j) for j in stopped_joints]
        if not self._joints or any(not 0 <= j < n for j in self._joints):
            raise ValueError(f"stopped_joints: must be non-empty indices in 0..{n - 1}")
        self._closing = as_vector("closing_direction", closing_direction, n)[self._joints]
        if not np.isfinite(noise_sd) or noise_sd <= 0.0:
            raise ValueError(f"noise_sd: must be a finite number > 0, got {noise_sd!r}")
        self._variance = float(noise_sd) ** 2
        self._grid = np.asarray(grid, dtype=np.float64)
        if self._grid.ndim != 1 or self._grid.size < 2 or np.any(np.diff(self._grid) <= 0.0):
            raise ValueError("grid: must be a 1-D increasing array of at least 2 path fractions")
        for name, q in (("hold_quantile", hold_quantile), ("restart_quantile", restart_quantile)):
            if not 0.0 < q < 1.0:
                raise ValueError(f"{name}: must lie in (0, 1), got {q!r}")
        self._hold_q, self._restart_q = float(hold_quantile), float(restart_quantile)
        if boxcar < 1:
            raise ValueError("boxcar: must be >= 1 sample")
        self._boxcar = int(boxcar)
        limits = synergy.joint_limits
        # Each candidate's contact angles, (S, J): where the object would stop the joints.
        path = self._origin + self._grid[:, None] * self._direction
        self._contacts = np.array([limits.clip(np.asarray(synergy(p)))[self._joints] for p in path])
        self.reset()

    def reset(self, position: ArrayLike | None = None) -> None:
        """At rest at ``position`` (M,), the prior restored."""
        self._p = start_position(self.synergy, position)
        q = np.asarray(self.synergy(self._p), dtype=np.float64)
        self._commands: deque[FloatArray] = deque([q.copy()] * self._boxcar, maxlen=self._boxcar)
        self._servo = q.copy()  # the servo output the next feedback will show, before the object
        self._log_likelihood = np.zeros(self._grid.size)
        self._was_closing = False

    @property
    def position(self) -> FloatArray:
        return self._p.copy()

    def posterior(self) -> FloatArray:
        """The posterior of ``s_c`` on the grid, shape ``(S,)``, summing to 1."""
        w = np.exp(self._log_likelihood - self._log_likelihood.max())
        return np.asarray(w / w.sum())

    def _quantile(self, q: float) -> float:
        cdf = np.cumsum(self.posterior())
        return float(self._grid[min(int(np.searchsorted(cdf, q)), self._grid.size - 1)])

    def step(self, feedback: ArrayLike, command: ArrayLike) -> FloatArray:
        """Condition on ``p'_f[k]`` (N,), integrate ``v_c[k]`` (M,) and return ``p'_c[k]`` (N,)."""
        fb, v = checked_inputs(self.synergy, feedback, command)
        servo = self._servo[self._joints]
        beyond = (servo - self._contacts) * self._closing > 0.0
        predicted = np.where(beyond, self._contacts, servo)  # (S, J)
        self._log_likelihood -= 0.5 * np.sum((fb[self._joints] - predicted) ** 2, axis=1) / self._variance
        closing = float(v @ self._direction) > 0.0
        if self._was_closing and not closing:
            restart = self._quantile(self._restart_q)
            self._p = pulled_onto_contact(self._p, self._origin, self._direction, restart)
        self._was_closing = closing
        p = self.synergy.control_box.clip(self._p + v * self.dt)
        self._p = pulled_onto_contact(p, self._origin, self._direction, self._quantile(self._hold_q))
        q = np.asarray(self.synergy(self._p), dtype=np.float64)
        self._commands.append(q)
        self._servo = np.mean(self._commands, axis=0)
        return q
