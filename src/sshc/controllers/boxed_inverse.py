"""Inverse feedback (paper Eq. 3) with the inverse and the command kept inside the control box."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from sshc._validate import FloatArray, as_nonnegative_int, as_positive
from sshc.controllers.base import checked_inputs, start_position
from sshc.synergy.base import SynergyMap
from sshc.synergy.inverse import least_squares_inverse

__all__ = ["BoxedInverseFeedbackController"]


class BoxedInverseFeedbackController:
    """``p_f = LPF(clip(G^-1(p'_f)))``, ``p_c = clip(p_f + lead * v_c dt)``, ``p'_c = G(p_c)``.

    The same baseline as :class:`~sshc.controllers.inverse_feedback.InverseFeedbackController`
    (first-order low-pass ``y += alpha (u - y)``, ``alpha = 1 - exp(-2 pi f_c dt)``), except that
    the least-squares inverse and the commanded position are clipped to the control box. Maps that
    are flat outside their box (the ROC tables clamp to [0, 1]) give the unconstrained Gauss-Newton
    inverse a zero Jacobian there: once noise carries the estimate past the edge it never returns,
    and the hand stops answering the command. Clipping removes that failure and nothing else.

    Parameters
    ----------
    synergy : SynergyMap
    dt : float
        Sample interval, s.
    cutoff_hz : float
        Low-pass cutoff ``f_c``, Hz.
    lead_steps : int
        Samples of command velocity added to the feedback position (5: the loop delay).
    """

    name = "inverse_feedback"

    def __init__(
        self, synergy: SynergyMap, dt: float = 0.02, cutoff_hz: float = 2.0, lead_steps: int = 5
    ) -> None:
        self.synergy = synergy
        self.dt = as_positive("dt", dt)
        self.cutoff_hz = as_positive("cutoff_hz", cutoff_hz)
        self.lead_steps = as_nonnegative_int("lead_steps", lead_steps)
        self._alpha = 1.0 - float(np.exp(-2.0 * np.pi * self.cutoff_hz * self.dt))
        self._p_f = start_position(synergy, None)
        self._p_c = self._p_f.copy()

    def reset(self, position: ArrayLike | None = None) -> None:
        self._p_f = start_position(self.synergy, position)
        self._p_c = self._p_f.copy()

    @property
    def position(self) -> FloatArray:
        return self._p_c.copy()

    def step(self, feedback: ArrayLike, command: ArrayLike) -> FloatArray:
        q_f, v_c = checked_inputs(self.synergy, feedback, command)
        box = self.synergy.control_box
        raw = box.clip(least_squares_inverse(self.synergy, q_f, self._p_f))
        self._p_f = self._p_f + self._alpha * (raw - self._p_f)
        self._p_c = box.clip(self._p_f + self.lead_steps * self.dt * v_c)
        return self.synergy.joint_limits.clip(self.synergy(self._p_c))
