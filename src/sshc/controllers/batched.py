"""Batched controllers: B copies of a controller stepped together on a leading batch axis.

Each batched controller runs, per member, the arithmetic of its single counterpart
(:class:`~sshc.controllers.sshc.SSHController`, :class:`~sshc.controllers.integrator.IntegratorController`,
:class:`~sshc.controllers.inverse_feedback.InverseFeedbackController`) on arrays ``feedback`` (B, N)
and ``command`` (B, M), and agrees with it to rounding. :func:`batched_controller` makes the batched
version of a single controller, or returns None for a controller it does not know (the caller then
loops over the single one). A controller that batches itself (the SSHC) is batched on any map; the
two baselines only on an affine one.

The batched SSHC is :class:`~sshc.controllers.sshc.BatchedSSHC` itself (a single SSHC is a batch
of one): members that share ``Q`` and ``R`` (a batch of trials of one controller) share one
covariance while the model allows it.
"""

from __future__ import annotations

from typing import Protocol

import numpy as np
from numpy.typing import ArrayLike

from sshc._validate import FloatArray, as_positive
from sshc.controllers.base import start_position
from sshc.controllers.integrator import IntegratorController
from sshc.controllers.inverse_feedback import InverseFeedbackController
from sshc.controllers.sshc import BatchedSSHC
from sshc.synergy.base import SynergyMap
from sshc.synergy.inverse import least_squares_inverse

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

    An affine map is inverted for the whole batch with its pseudo-inverse (the single controller's
    least-squares solution, to rounding); any other map member by member with
    :func:`~sshc.synergy.inverse.least_squares_inverse`.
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
        affine = synergy.affine()
        self._affine = affine
        self._pinv = None if affine is None else np.linalg.pinv(affine[1])
        self.reset()

    def reset(self, position: ArrayLike | None = None) -> None:
        self._p_f = _start_positions(self.synergy, self.size, position)
        self._p_c = self._p_f.copy()

    @property
    def position(self) -> FloatArray:
        return self._p_c.copy()

    def _inverse(self, q_f: FloatArray) -> FloatArray:
        g = self.synergy
        if self._pinv is not None and self._affine is not None:
            return (q_f - self._affine[0]) @ self._pinv.T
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
    """B copies of ``controller`` (at rest) as one batched controller, or None if it cannot batch.

    A controller batches itself with its own ``batched_copies(size)`` method (the SSHC, the
    contact oracle; a subclass that does not define its own is not batched), on any map: the
    SSHC's copies (:class:`~sshc.controllers.sshc.BatchedSSHC`) linearise a map that is not affine
    member by member, at each member's own estimate. A piecewise map (ROC tables) has Jacobians
    that jump at its breakpoints, so members equal only to rounding could linearise on different
    pieces; a member and its single run differ by rounding (the single run takes the kernel's
    one-member paths) and, like any decision the features take on a threshold, that could split
    them, but measured on the MPL's ROC tables the batched members stay within rounding of their
    single runs across the breakpoints (docs/long-sessions.md; ``tests/test_batched_nonaffine.py``).
    The contact oracle integrates the command alone, so a rounding difference in ``G`` never enters
    its state. The two baselines known here are batched on an affine map only (where their batched
    arithmetic is measured against the single one); on any other map the caller loops over the
    single one.
    """
    synergy = getattr(controller, "synergy", None)
    if not isinstance(synergy, SynergyMap):
        return None
    # A class says how to batch itself; only its own method counts: a subclass may change the
    # behaviour its parent's batched copies have.
    copies = vars(type(controller)).get("batched_copies")
    if callable(copies):
        out: BatchedController = copies(controller, size)
        return out
    if synergy.affine() is None:
        return None
    if type(controller) is IntegratorController and isinstance(controller, IntegratorController):
        return BatchedIntegrator(controller.synergy, size, controller.dt)
    if type(controller) is InverseFeedbackController and isinstance(controller, InverseFeedbackController):
        return BatchedInverseFeedback(
            controller.synergy,
            size,
            controller.dt,
            controller.cutoff_hz,
            controller.lead_steps,
            clip_to_box=controller.clip_to_box,
        )
    return None
