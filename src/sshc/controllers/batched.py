"""Batched controllers: B copies of a controller stepped together on a leading batch axis.

Each batched controller runs, per member, the arithmetic of its single counterpart
(:class:`~sshc.controllers.sshc.SSHController`, :class:`~sshc.controllers.integrator.IntegratorController`,
:class:`~sshc.controllers.inverse_feedback.InverseFeedbackController`) on arrays ``feedback`` (B, N)
and ``command`` (B, M), and agrees with it to rounding. :func:`batched_controller` makes the batched
version of a single controller, or returns None for a controller it does not know (the caller then
loops over the single one); it batches controllers on a linear map only.

The batched SSHC steps :mod:`sshc.estimation.batched`: members that share ``Q`` and ``R`` (a batch
of trials of one controller) share one covariance when the model allows it (linear map, fixed
``Q``); with adaptive noise each member has its own.
"""

from __future__ import annotations

from typing import Protocol

import numpy as np
from numpy.typing import ArrayLike

from sshc._validate import FloatArray, as_positive
from sshc.controllers.base import start_position
from sshc.controllers.integrator import IntegratorController
from sshc.controllers.inverse_feedback import InverseFeedbackController
from sshc.controllers.sshc import SSHController
from sshc.estimation.batched import (
    BatchedParams,
    BatchedState,
    batched_initial_state,
    batched_output_position,
    batched_step,
)
from sshc.estimation.batched_members import batched_jacobian
from sshc.estimation.model import SSHCParams
from sshc.estimation.push import PushRestart
from sshc.estimation.restarts import RestartModel, after_step, before_step
from sshc.estimation.stall import StallRestart
from sshc.synergy.base import SynergyMap
from sshc.synergy.inverse import least_squares_inverse
from sshc.synergy.linear import LinearSynergy

__all__ = [
    "BatchedController",
    "BatchedIntegrator",
    "BatchedInverseFeedback",
    "BatchedSSHC",
    "batched_controller",
]


class BatchedController(Protocol):
    """B controllers of one kind: ``reset``, ``step`` and ``position`` on a leading batch axis."""

    name: str
    synergy: SynergyMap
    size: int

    def reset(self, position: ArrayLike | None = None) -> None:
        """Start every member at rest at ``position``: (M,) for all, or (B, M); None as the single one."""
        ...

    def step(self, feedback: ArrayLike, command: ArrayLike) -> FloatArray:
        """Consume ``p'_f[k]`` (B, N) and ``v_c[k]`` (B, M); return ``p'_c[k]`` (B, N)."""
        ...

    @property
    def position(self) -> FloatArray:
        """The control-space positions (B, M) behind the last joint commands."""
        ...


def _start_positions(synergy: SynergyMap, size: int, position: ArrayLike | None) -> FloatArray:
    if position is None or np.ndim(position) == 1:
        return np.tile(start_position(synergy, position), (size, 1))
    rows = np.asarray(position, dtype=np.float64)
    if rows.shape != (size, synergy.n_controls):
        raise ValueError(f"position: expected shape ({synergy.n_controls},) or {(size, synergy.n_controls)}")
    return np.stack([start_position(synergy, row) for row in rows])


def _inputs(
    synergy: SynergyMap, size: int, feedback: ArrayLike, command: ArrayLike
) -> tuple[FloatArray, FloatArray]:
    """Validate one step's inputs: finite arrays (B, N) and (B, M)."""
    out = []
    for name, value, dim in (
        ("feedback", feedback, synergy.n_joints),
        ("command", command, synergy.n_controls),
    ):
        arr = np.asarray(value, dtype=np.float64)
        if arr.shape != (size, dim) or not np.all(np.isfinite(arr)):
            raise ValueError(f"{name}: expected finite values of shape {(size, dim)}, got {arr.shape}")
        out.append(arr)
    return out[0], out[1]


class BatchedSSHC:
    """B State-Space Hand Controllers (:class:`~sshc.controllers.sshc.SSHController`), one params each.

    Parameters
    ----------
    params : SSHCParams or sequence of SSHCParams
        One for all B members, or one per member (see :class:`~sshc.estimation.batched.BatchedParams`).
    size : int
        B (ignored when ``params`` is a sequence).
    initial_variance : float
        Diagonal of the initial covariances.
    stall, push : StallRestart or PushRestart, or None
        As for :class:`~sshc.controllers.sshc.SSHController`: the restart tests, one per member.
    """

    name = "sshc"

    def __init__(
        self,
        params: SSHCParams | tuple[SSHCParams, ...],
        size: int = 1,
        *,
        initial_variance: float = 1e-4,
        stall: StallRestart | None = None,
        push: PushRestart | None = None,
    ) -> None:
        members = (params,) * int(size) if isinstance(params, SSHCParams) else tuple(params)
        self.bparams = BatchedParams(members)
        self.synergy = self.bparams.synergy
        self.size = self.bparams.size
        self.initial_variance = initial_variance
        self.stall, self.push = stall, push
        self._restart_model = RestartModel(members[0], stall, push)
        self._r_f = np.stack([member.r_f for member in members])
        self.reset()

    def reset(self, position: ArrayLike | None = None) -> None:
        p0 = _start_positions(self.synergy, self.size, position)
        v = self.initial_variance
        self._state = batched_initial_state(self.bparams, p0, position_variance=v, velocity_variance=v)
        self._restarts = self._restart_model.initial(self.size)

    @property
    def state(self) -> BatchedState:
        """The filters' state after the last step."""
        return self._state

    @property
    def position(self) -> FloatArray:
        return batched_output_position(self.bparams, self._state)

    def step(self, feedback: ArrayLike, command: ArrayLike) -> FloatArray:
        q_f, v_c = _inputs(self.synergy, self.size, feedback, command)
        if not self._restart_model.active:
            self._state, out = batched_step(self.bparams, self._state, q_f, v_c)
            return out
        # The same composition as SSHController.step, for B members at once.
        m = self.synergy.n_controls
        x_in, commands_in = self._state.x, self._state.commands
        g_p = np.asarray(self.synergy.evaluate_batch(x_in[:, :m]), dtype=np.float64)
        jac = np.broadcast_to(
            batched_jacobian(self.bparams, x_in[:, :m], g_p), (self.size, *g_p.shape[1:], m)
        )
        self._restarts, x, commands, p = before_step(
            self._restart_model, self._restarts, x_in, commands_in, g_p, jac, q_f, v_c, self._r_f
        )
        if x is not x_in or commands is not commands_in:  # a test restarted some member
            self._state = self._state._replace(x=x, commands=commands)
        self._state, out = batched_step(self.bparams, self._state, q_f, v_c)
        self._restarts = after_step(self._restart_model, self._restarts, p, v_c, self.synergy.control_box)
        return out


class BatchedIntegrator:
    """B :class:`~sshc.controllers.integrator.IntegratorController`: ``p = clip(p + v_c dt)``, ``G(p)``."""

    name = "integrator"

    def __init__(self, synergy: SynergyMap, size: int = 1, dt: float = 0.02) -> None:
        self.synergy = synergy
        self.size = int(size)
        self.dt = as_positive("dt", dt)
        self.reset()

    def reset(self, position: ArrayLike | None = None) -> None:
        self._p = _start_positions(self.synergy, self.size, position)

    @property
    def position(self) -> FloatArray:
        return self._p.copy()

    def step(self, feedback: ArrayLike, command: ArrayLike) -> FloatArray:
        _, v_c = _inputs(self.synergy, self.size, feedback, command)
        g = self.synergy
        self._p = self._constrain(self._p + v_c * self.dt)
        return g.joint_limits.clip(np.asarray(g.evaluate_batch(self._p), dtype=np.float64))

    def _constrain(self, p: FloatArray) -> FloatArray:
        """Where the integrated positions ``(B, M)`` may be: the control box (subclasses may narrow it)."""
        return self.synergy.control_box.clip(p)


class BatchedInverseFeedback:
    """B :class:`~sshc.controllers.inverse_feedback.InverseFeedbackController` (paper Eq. 3).

    A :class:`~sshc.synergy.linear.LinearSynergy` is inverted for the whole batch with its
    pseudo-inverse (the single controller's least-squares solution, to rounding); any other map
    member by member with :func:`~sshc.synergy.inverse.least_squares_inverse`.
    """

    name = "inverse_feedback"

    def __init__(
        self,
        synergy: SynergyMap,
        size: int = 1,
        dt: float = 0.02,
        cutoff_hz: float = 2.0,
        lead_steps: int = 5,
        *,
        clip_to_box: bool = False,
    ) -> None:
        single = InverseFeedbackController(synergy, dt, cutoff_hz, lead_steps, clip_to_box=clip_to_box)
        self.synergy = synergy
        self.size = int(size)
        self.dt, self.cutoff_hz, self.lead_steps = single.dt, single.cutoff_hz, single.lead_steps
        self.clip_to_box = single.clip_to_box
        self._alpha = single._alpha
        self._pinv = np.linalg.pinv(synergy.weights) if type(synergy) is LinearSynergy else None
        self.reset()

    def reset(self, position: ArrayLike | None = None) -> None:
        self._p_f = _start_positions(self.synergy, self.size, position)
        self._p_c = self._p_f.copy()

    @property
    def position(self) -> FloatArray:
        return self._p_c.copy()

    def _inverse(self, q_f: FloatArray) -> FloatArray:
        g = self.synergy
        if self._pinv is not None and isinstance(g, LinearSynergy):
            return (q_f - g.origin) @ self._pinv.T
        return np.stack([least_squares_inverse(g, q, p) for q, p in zip(q_f, self._p_f, strict=True)])

    def step(self, feedback: ArrayLike, command: ArrayLike) -> FloatArray:
        q_f, v_c = _inputs(self.synergy, self.size, feedback, command)
        raw = self._inverse(q_f)
        box = self.synergy.control_box
        if self.clip_to_box:
            raw = box.clip(raw)
        self._p_f = self._p_f + self._alpha * (raw - self._p_f)
        self._p_c = self._p_f + self.lead_steps * self.dt * v_c
        if self.clip_to_box:
            self._p_c = box.clip(self._p_c)
        q = np.asarray(self.synergy.evaluate_batch(self._p_c), dtype=np.float64)
        return self.synergy.joint_limits.clip(q)


def batched_controller(controller: object, size: int) -> BatchedController | None:
    """B copies of ``controller`` (at rest) as one batched controller, or None if its kind is unknown.

    Known: :class:`SSHController`, :class:`IntegratorController`, :class:`InverseFeedbackController`
    (exactly those classes; subclasses may change the behaviour and are not batched), and any class
    that defines its own ``batched_copies(self, size)`` method, on a
    :class:`~sshc.synergy.linear.LinearSynergy`. Other maps are left to the single controllers: a
    piecewise map's Jacobian (ROC tables) jumps at its breakpoints, where the batched and single
    steps, equal only to rounding, could linearise on different pieces.
    """
    if type(getattr(controller, "synergy", None)) is not LinearSynergy:
        return None
    kind = type(controller)
    # A class may say how to batch itself; only its own method counts (not one it inherits).
    own = vars(kind).get("batched_copies")
    if own is not None:
        return own(controller, size)
    if kind is SSHController and isinstance(controller, SSHController):
        return BatchedSSHC(
            controller.params,
            size,
            initial_variance=controller.initial_variance,
            stall=controller.stall,
            push=controller.push,
        )
    if kind is IntegratorController and isinstance(controller, IntegratorController):
        return BatchedIntegrator(controller.synergy, size, controller.dt)
    if kind is InverseFeedbackController and isinstance(controller, InverseFeedbackController):
        return BatchedInverseFeedback(
            controller.synergy,
            size,
            controller.dt,
            controller.cutoff_hz,
            controller.lead_steps,
            clip_to_box=controller.clip_to_box,
        )
    return None
