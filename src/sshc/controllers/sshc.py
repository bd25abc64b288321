"""The State-Space Hand Controller as a stateful object for real-time loops.

It holds an :class:`~sshc.estimation.ekf.SSHCState` and calls a pure step: the structure-aware
:func:`~sshc.estimation.fast.fast_sshc_step` by default, the dense
:func:`~sshc.estimation.ekf.sshc_step` (the reference, and the only one with adaptive process
noise) when asked or needed. All the maths live there; both agree to rounding (tested). With
``stall=StallRestart()`` and ``push=PushRestart()`` it also runs the tests of
:mod:`sshc.estimation.restarts` beside the filter and restarts the estimate where they say.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike

from sshc._validate import FloatArray
from sshc.controllers.base import checked_inputs, start_position
from sshc.estimation.ekf import (
    GaussianState,
    SSHCState,
    initial_state,
    output_position,
    position_jacobian,
    sshc_step,
)
from sshc.estimation.fast import fast_sshc_step
from sshc.estimation.model import SSHCParams
from sshc.estimation.push import PushRestart
from sshc.estimation.restarts import RestartModel, Restarts, after_step, before_step
from sshc.estimation.stall import StallRestart

__all__ = ["Implementation", "SSHController"]

Implementation = Literal["auto", "fast", "dense"]
Step = Callable[[SSHCParams, SSHCState, FloatArray, FloatArray], tuple[SSHCState, FloatArray]]


class SSHController:
    """Real-time shell around the SSHC's pure step.

    Parameters
    ----------
    params : SSHCParams
        The filter's model; immutable.
    initial_variance : float
        Diagonal of the initial covariance, for position and velocity alike.
    implementation : {"auto", "fast", "dense"}
        Which pure step runs: ``"fast"`` (:mod:`sshc.estimation.fast`), ``"dense"``
        (:func:`~sshc.estimation.ekf.sshc_step`), or ``"auto"``: fast unless ``params.adaptive`` is
        set, which only the dense step implements.
    stall : StallRestart or None
        Keep the stall posteriors of :mod:`sshc.estimation.stall` and restart the position
        estimate from them when the command reverses; None (default): no such restart.
    push : PushRestart or None
        Test at rest whether the environment moved the hand (:mod:`sshc.estimation.push`) and
        restart the estimate where it went; None (default): no such restart.

    Examples
    --------
    >>> import numpy as np
    >>> from sshc import SSHController, default_params, paper_synergy
    >>> ctl = SSHController(default_params(paper_synergy()))
    >>> ctl.step(np.array([1.0, 1.0, -1.0]), np.array([0.5, 0.0])).shape
    (3,)
    """

    name = "sshc"

    def __init__(
        self,
        params: SSHCParams,
        *,
        initial_variance: float = 1e-4,
        implementation: Implementation = "auto",
        stall: StallRestart | None = None,
        push: PushRestart | None = None,
    ) -> None:
        adaptive = params.adaptive is not None
        if implementation not in ("auto", "fast", "dense"):
            raise ValueError(f"implementation: must be 'auto', 'fast' or 'dense', got {implementation!r}")
        if implementation == "fast" and adaptive:
            raise ValueError("implementation='fast': adaptive process noise needs the dense step")
        use_fast = implementation == "fast" or (implementation == "auto" and not adaptive)
        self._step: Step = fast_sshc_step if use_fast else sshc_step
        self.implementation = "fast" if use_fast else "dense"
        self.params = params
        self.synergy = params.synergy
        self.initial_variance = initial_variance
        self.stall, self.push = stall, push
        self._restart_model = RestartModel(params, stall, push)
        self._state = self._fresh(None)
        self._restarts = self._restart_model.initial(1)

    def _fresh(self, position: ArrayLike | None) -> SSHCState:
        p0 = start_position(self.synergy, position)
        v = self.initial_variance
        return initial_state(self.params, p0, position_variance=v, velocity_variance=v)

    def reset(self, position: ArrayLike | None = None) -> None:
        self._state = self._fresh(position)
        self._restarts = self._restart_model.initial(1)

    @property
    def restarts(self) -> Restarts:
        """The restart tests' state (a batch of one; None where a test is off)."""
        return self._restarts

    @property
    def state(self) -> SSHCState:
        """The filter's state after the last step (immutable arrays are not copied)."""
        return self._state

    @property
    def position(self) -> FloatArray:
        """Eq. 19's ``p[k+d_c+1]``, the control-space position behind the last joint command."""
        return output_position(self.params, self._state.belief.x)

    def step(self, feedback: ArrayLike, command: ArrayLike) -> FloatArray:
        """Consume ``p'_f[k]`` (N,) and ``v_c[k]`` (M,); return ``p'_c[k]`` (N,)."""
        q_f, v_c = checked_inputs(self.synergy, feedback, command)
        if not self._restart_model.active:
            self._state, out = self._step(self.params, self._state, q_f, v_c)
            return out
        params, m = self.params, self.params.n_controls
        belief = self._state.belief
        g_p = np.asarray(self.synergy(belief.x[:m]), dtype=np.float64)
        jac = position_jacobian(params, belief.x[:m], g_p)
        x_in, commands_in = belief.x[None], self._state.commands[None]
        self._restarts, x, commands, p = before_step(
            self._restart_model,
            self._restarts,
            x_in,
            commands_in,
            g_p[None],
            jac[None],
            q_f[None],
            v_c[None],
            params.r_f[None],
        )
        if x is not x_in or commands is not commands_in:  # a test restarted the estimate
            self._state = self._state._replace(belief=GaussianState(x[0], belief.P), commands=commands[0])
        self._state, out = self._step(params, self._state, q_f, v_c)
        box = self.synergy.control_box
        self._restarts = after_step(self._restart_model, self._restarts, p, v_c[None], box)
        return out
