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
from sshc.controllers.batched import BatchedIntegrator
from sshc.controllers.integrator import IntegratorController
from sshc.synergy.base import SynergyMap

__all__ = ["BatchedContactOracle", "ContactOracle", "pulled_onto_contact"]


def pulled_onto_contact(
    p: FloatArray, origin: FloatArray, direction: FloatArray, contact: float
) -> FloatArray:
    """``p`` ``(..., M)``, each position past the contact along the path pulled back onto it.

    The path is ``origin + s direction``; a position whose path coordinate ``s`` exceeds
    ``contact`` moves back along ``direction`` by the excess. One position or a stack of them.
    """
    past = (p - origin) @ direction / (direction @ direction) - contact
    return np.where((past > 0.0)[..., None], p - past[..., None] * direction, p)


class ContactOracle(IntegratorController):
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
        super().__init__(synergy, dt)
        m = synergy.n_controls
        self._origin = as_vector("path_origin", path_origin, m)
        self._direction = as_vector("path_velocity", path_velocity, m)
        if not np.any(self._direction):
            raise ValueError("path_velocity: must be nonzero")
        self._contact = float(contact_fraction)

    def _constrain(self, p: FloatArray) -> FloatArray:
        """Pull the position back onto the contact along the path if it passed it, then the box."""
        return super()._constrain(pulled_onto_contact(p, self._origin, self._direction, self._contact))

    def batched_copies(self, size: int) -> BatchedContactOracle:
        """``size`` copies at rest, stepped together (:func:`sshc.controllers.batched.batched_controller`)."""
        return BatchedContactOracle(self.synergy, self._origin, self._direction, self._contact, size, self.dt)


class BatchedContactOracle(BatchedIntegrator):
    """B :class:`ContactOracle` with one path and contact: the same arithmetic on ``(B, M)`` positions."""

    name = "contact_oracle"

    def __init__(
        self,
        synergy: SynergyMap,
        path_origin: FloatArray,
        path_velocity: FloatArray,
        contact_fraction: float,
        size: int = 1,
        dt: float = 0.02,
    ) -> None:
        self._origin, self._direction, self._contact = path_origin, path_velocity, contact_fraction
        super().__init__(synergy, size, dt)

    def _constrain(self, p: FloatArray) -> FloatArray:
        return super()._constrain(pulled_onto_contact(p, self._origin, self._direction, self._contact))
