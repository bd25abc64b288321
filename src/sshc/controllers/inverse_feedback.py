"""Baseline 2: feedback through the inverse map (paper Eq. 3, Fig. 2)."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from sshc._validate import FloatArray, as_nonnegative_int, as_positive
from sshc.controllers.base import checked_inputs, start_position
from sshc.synergy.base import SynergyMap
from sshc.synergy.inverse import least_squares_inverse

__all__ = ["InverseFeedbackController"]


class InverseFeedbackController:
    """``p_f = LPF(G^-1(p'_f))``, ``p_c = p_f + lead * v_c dt``, ``p'_c = G(p_c)``.

    ``G^-1`` is the least-squares inverse (:func:`sshc.synergy.inverse.least_squares_inverse`);
    the low-pass filter is first order, ``y += alpha (u - y)`` with
    ``alpha = 1 - exp(-2 pi f_c dt)``.

    Parameters
    ----------
    synergy : SynergyMap
    dt : float
        Sample interval, s.
    cutoff_hz : float
        Low-pass cutoff ``f_c``, Hz.
    lead_steps : int
        How many samples of command velocity are added to the feedback position. ``1`` is Eq. 3
        as printed; the default ``d_f + d_c + 1 = 5`` compensates the paper plant's loop delay,
        the same horizon as the SSHC's Eq. 19, so that the baseline is not handicapped by
        commanding a position the hand cannot reach in time.
    clip_to_box : bool
        Clip the least-squares inverse and the commanded position to the control box. Maps that
        are flat outside their box (the ROC tables clamp to [0, 1]) give the Gauss-Newton inverse
        a zero Jacobian there: once noise carries the estimate past the edge it never returns and
        the hand stops answering the command. Clipping removes that failure and nothing else.
    """

    name = "inverse_feedback"

    def __init__(
        self,
        synergy: SynergyMap,
        dt: float = 0.02,
        cutoff_hz: float = 2.0,
        lead_steps: int = 5,
        *,
        clip_to_box: bool = False,
    ) -> None:
        self.synergy = synergy
        self.dt = as_positive("dt", dt)
        self.cutoff_hz = as_positive("cutoff_hz", cutoff_hz)
        self.lead_steps = as_nonnegative_int("lead_steps", lead_steps)
        self.clip_to_box = bool(clip_to_box)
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
        raw = least_squares_inverse(self.synergy, q_f, self._p_f)
        box = self.synergy.control_box
        if self.clip_to_box:
            raw = box.clip(raw)
        self._p_f = self._p_f + self._alpha * (raw - self._p_f)
        self._p_c = self._p_f + self.lead_steps * self.dt * v_c
        if self.clip_to_box:
            self._p_c = box.clip(self._p_c)
        return self.synergy.joint_limits.clip(self.synergy(self._p_c))
