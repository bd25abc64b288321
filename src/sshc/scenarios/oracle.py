"""A reference for the release scenarios: an integrator that is told where the object is.

No controller that sees only noisy feedback can reopen a hand faster than one that knows the
contact exactly. :class:`ContactOracle` integrates the command (Eq. 2) like the integrator baseline,
but never lets its position pass the contact along the closing path, so at the reversal its
command sits exactly on the object. Its release latency is what the plant (servo delay, joint
speeds, the release distance) leaves for a perfect estimator; it is reported beside the
controllers as ``contact_oracle`` so that a latency target can be read against it.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from sshc._validate import FloatArray, as_vector
from sshc.controllers.base import checked_inputs, start_position
from sshc.synergy.base import SynergyMap

__all__ = ["ContactOracle"]


class ContactOracle:
    """Eq. 2 integration, stopped where the closing path meets the object.

    Parameters
    ----------
    synergy : SynergyMap
        The map ``G`` (its control box clips the position, as for the integrator).
    path_origin : array_like, shape (M,)
        ``p(0)``, the start of the closing path.
    path_velocity : array_like, shape (M,)
        Direction of the closing path, nonzero: ``p(s) = path_origin + s path_velocity``.
    contact_fraction : float
        ``s`` at which the object stops the hand; the position's path coordinate never exceeds it.
    dt : float
        Sample period, s.
    """

    name = "contact_oracle"

    def __init__(
        self,
        synergy: SynergyMap,
        path_origin: ArrayLike,
        path_velocity: ArrayLike,
        contact_fraction: float,
        *,
        dt: float = 0.02,
    ) -> None:
        m = synergy.n_controls
        self.synergy = synergy
        self._origin = as_vector("path_origin", path_origin, m)
        self._direction = as_vector("path_velocity", path_velocity, m)
        if not np.any(self._direction):
            raise ValueError("path_velocity: must be nonzero")
        self._contact = float(contact_fraction)
        self._dt = float(dt)
        self._p = start_position(synergy, None)

    def reset(self, position: ArrayLike | None = None) -> None:
        self._p = start_position(self.synergy, position)

    @property
    def position(self) -> FloatArray:
        return self._p.copy()

    def step(self, feedback: ArrayLike, command: ArrayLike) -> FloatArray:
        """Integrate ``v_c[k]`` (M,), stop at the contact, return ``G(p)`` (N,); ignores feedback."""
        _, v_c = checked_inputs(self.synergy, feedback, command)
        p = self._p + self._dt * v_c
        d = self._direction
        past = float((p - self._origin) @ d / (d @ d)) - self._contact
        if past > 0.0:
            p = p - past * d
        self._p = self.synergy.control_box.clip(p)
        return np.asarray(self.synergy(self._p), dtype=np.float64)
