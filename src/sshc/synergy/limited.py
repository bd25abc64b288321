"""A synergy map seen through the hand's joint limits: ``G_lim(p) = clip(G(p), lower, upper)``.

A hand cannot show a joint beyond its limit, so when a map leaves the limits (the MPL ROC tables
do at their closed ends, the eigengrasp boxes do at their edges) the feedback of that joint reads
``clip(G(p))``, not ``G(p)``. An estimator whose measurement model is the raw G mistakes the limit
for an object and pulls its estimate back against the command; with :class:`JointLimitedSynergy`
as its model, a joint at its limit simply stops carrying information about p: its Jacobian row is
0 (where G sits exactly on a limit, the derivative from inside is kept).
"""

from __future__ import annotations

import numpy as np

from sshc._validate import FloatArray
from sshc.synergy.base import Box, SynergyMap

__all__ = ["JointLimitedSynergy"]


class JointLimitedSynergy(SynergyMap):
    """``clip(G(p))`` to G's joint limits, with the matching Jacobian.

    Parameters
    ----------
    base : SynergyMap
        The raw map; its box, limits and joint names are kept.
    """

    def __init__(self, base: SynergyMap) -> None:
        if isinstance(base, JointLimitedSynergy):
            base = base.base
        self._base = base
        self.joint_names = tuple(base.joint_names)

    def stays_within_limits(self) -> bool:
        return True

    @property
    def base(self) -> SynergyMap:
        """The raw map."""
        return self._base

    @property
    def n_controls(self) -> int:
        return self._base.n_controls

    @property
    def n_joints(self) -> int:
        return self._base.n_joints

    @property
    def control_box(self) -> Box:
        return self._base.control_box

    @property
    def joint_limits(self) -> Box:
        return self._base.joint_limits

    def __call__(self, p: FloatArray) -> FloatArray:
        return self.joint_limits.clip(np.asarray(self._base(p), dtype=np.float64))

    def evaluate_batch(self, p: FloatArray) -> FloatArray:
        return self.joint_limits.clip(np.asarray(self._base.evaluate_batch(p), dtype=np.float64))

    def jacobian(self, p: FloatArray) -> FloatArray:
        """``dG/dp`` with the rows of joints strictly beyond a limit set to 0, shape ``(N, M)``.

        On a limit exactly the row is kept (the derivative from inside the limits), so a joint
        resting on its limit can still be seen leaving it.
        """
        q = np.asarray(self._base(p), dtype=np.float64)
        jac = np.array(self._base.jacobian(p), dtype=np.float64)
        lim = self.joint_limits
        jac[(q > lim.upper) | (q < lim.lower)] = 0.0
        return jac

    def linearise_batch(self, p: FloatArray) -> tuple[FloatArray, FloatArray]:
        """:meth:`evaluate_batch` and :meth:`jacobian_batch` from one evaluation of the raw map."""
        value, jac = self._base.linearise_batch(p)
        q = np.asarray(value, dtype=np.float64)
        jac = np.array(jac, dtype=np.float64)
        lim = self.joint_limits
        jac[(q > lim.upper) | (q < lim.lower)] = 0.0
        return np.minimum(lim.upper, np.maximum(lim.lower, q)), jac  # Box.clip's values, fewer calls

    def __repr__(self) -> str:
        return f"JointLimitedSynergy({self._base!r})"
