"""Baseline 1: open-loop integration of the command velocity (paper Eq. 2)."""

from __future__ import annotations

from numpy.typing import ArrayLike

from sshc._validate import FloatArray, as_positive
from sshc.controllers.base import checked_inputs, start_position
from sshc.synergy.base import SynergyMap

__all__ = ["IntegratorController"]


class IntegratorController:
    """``p_c[k] = clip(p_c[k-1] + v_c[k] dt)``, ``p'_c = G(p_c)``; feedback is ignored.

    The position is clipped to the control-space box, as MiniVIE does with ROC positions in [0, 1].
    """

    name = "integrator"

    def __init__(self, synergy: SynergyMap, dt: float = 0.02) -> None:
        self.synergy = synergy
        self.dt = as_positive("dt", dt)
        self._p = start_position(synergy, None)

    def reset(self, position: ArrayLike | None = None) -> None:
        self._p = start_position(self.synergy, position)

    @property
    def position(self) -> FloatArray:
        return self._p.copy()

    def step(self, feedback: ArrayLike, command: ArrayLike) -> FloatArray:
        _, v_c = checked_inputs(self.synergy, feedback, command)
        self._p = self._constrain(self._p + v_c * self.dt)
        return self.synergy.joint_limits.clip(self.synergy(self._p))

    def _constrain(self, p: FloatArray) -> FloatArray:
        """Where the integrated position may be: the control box (subclasses may narrow it)."""
        return self.synergy.control_box.clip(p)
