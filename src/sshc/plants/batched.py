"""B copies of a :class:`~sshc.plants.kinematic.KinematicHand` stepped together on a leading batch axis.

Every member runs exactly the single hand's per-sample arithmetic (box-car servo, object contact,
held joints, joint range, noisy delayed feedback), with its own :class:`numpy.random.Generator`.
The feedback noise does not depend on the hand's state, so each member's whole noise stream is
drawn at :meth:`BatchedKinematicHand.reset` in one call per member. A normal draw of shape ``(T,
N)`` yields the same numbers, in the same order, as T draws of shape ``(N,)``, so member ``b``'s
noise is bit for bit that of the single hand reset with the same seed; given the number of steps,
exactly as many numbers are drawn as the single hand would draw (more are drawn as needed if the
run goes on longer).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike

from sshc._validate import BoolArray, FloatArray
from sshc.plants.kinematic import KinematicHand

__all__ = ["BatchedKinematicHand"]

_CHUNK = 256  # rows of noise drawn at a time beyond the announced horizon


class BatchedKinematicHand:
    """B independent kinematic hands with the settings of one :class:`KinematicHand`.

    Parameters
    ----------
    hand : KinematicHand
        The template: open posture, closing direction, joint range, noise, servo and delays. Its
        current object (``hand.contact``) is the batch's initial object.
    size : int
        B >= 1.

    Attributes
    ----------
    n_joints : int
    size : int
    contact : ndarray, shape (N,)
        The object's contact positions, shared by all members (NaN: none).
    """

    def __init__(self, hand: KinematicHand, size: int) -> None:
        if not isinstance(hand, KinematicHand):
            raise ValueError(f"hand: expected a KinematicHand, got {type(hand).__name__}")
        if int(size) < 1:
            raise ValueError(f"size: must be >= 1, got {size!r}")
        self.template = hand
        self.size = int(size)
        self.n_joints = hand.n_joints
        self.contact = hand.contact.copy()
        self._rngs: list[np.random.Generator] = [np.random.default_rng(0) for _ in range(self.size)]
        self.reset(seeds=self._rngs, n_steps=0)

    # -- scenario controls ---------------------------------------------------------------
    def set_object(self, contact: ArrayLike | None) -> None:
        """Place an object for every member (per-joint contact positions, NaN for none), or remove it."""
        self.contact = self.template._check_contact(contact)

    def hold(self, joints: Sequence[int], positions: ArrayLike, members: ArrayLike | None = None) -> None:
        """Hold ``joints`` of the ``members`` (mask (B,), default all) at ``positions`` (B, len(joints))."""
        pos = np.asarray(positions, dtype=np.float64)
        if pos.shape != (self.size, len(joints)) or not np.all(np.isfinite(pos)):
            raise ValueError(f"positions: expected finite values of shape {(self.size, len(joints))}")
        mask = self._members(members)
        for k, j in enumerate(joints):
            if not 0 <= j < self.n_joints:
                raise ValueError(f"joints: index {j} outside 0..{self.n_joints - 1}")
            self._held[mask, j] = pos[mask, k]

    def release(self, members: ArrayLike | None = None) -> None:
        """Let every held joint of the ``members`` (mask (B,), default all) follow its servo again."""
        self._held[self._members(members)] = np.nan

    def _members(self, members: ArrayLike | None) -> BoolArray:
        if members is None:
            return np.ones(self.size, dtype=bool)
        mask = np.asarray(members, dtype=bool)
        if mask.shape != (self.size,):
            raise ValueError(f"members: expected a boolean mask of shape ({self.size},), got {mask.shape}")
        return mask

    # -- plant -----------------------------------------------------------------------------
    def reset(
        self,
        *,
        seeds: Sequence[int | Sequence[int] | np.random.Generator] | None = None,
        posture: ArrayLike | None = None,
        n_steps: int | None = None,
    ) -> FloatArray:
        """Start every member at rest at ``posture`` ((N,) or (B, N); default the open posture).

        ``seeds``: one int, entropy sequence or Generator per member (None keeps the current
        generators). ``n_steps``: how many steps will follow, to draw exactly that much noise up
        front. Returns the first feedback, (B, N).
        """
        hand = self.template
        if seeds is not None:
            if len(seeds) != self.size:
                raise ValueError(f"seeds: expected {self.size}, got {len(seeds)}")
            self._rngs = [
                s if isinstance(s, np.random.Generator) else np.random.default_rng(s) for s in seeds
            ]
        if posture is None:
            start = np.broadcast_to(hand.open_posture, (self.size, self.n_joints))
        else:
            start = np.broadcast_to(np.asarray(posture, dtype=np.float64), (self.size, self.n_joints))
            if not np.all(np.isfinite(start)):
                raise ValueError("posture: must be finite")
        start = hand.joint_range.clip(start)
        depth = hand.boxcar + hand.extra_delay
        self._commands = np.repeat(start[None], depth, axis=0)  # (depth, B, N), oldest first
        self._held = np.full((self.size, self.n_joints), np.nan)
        self._actual = start.copy()
        self._noise = np.empty((self.size, 0, self.n_joints))
        self._drawn = 0  # noise rows used so far
        if hand.noise_sd != 0.0:
            self._draw(hand.feedback_delay + (0 if n_steps is None else int(n_steps)))
        self._readings = np.stack([self._sense(self._actual) for _ in range(hand.feedback_delay)])
        return self._readings[0].copy()

    def _draw(self, rows: int) -> None:
        if rows <= 0:
            return
        fresh = np.stack(
            [rng.normal(0.0, self.template.noise_sd, (rows, self.n_joints)) for rng in self._rngs]
        )
        self._noise = np.concatenate([self._noise[:, self._drawn :], fresh], axis=1)
        self._drawn = 0

    def _sense(self, actual: FloatArray) -> FloatArray:
        if self.template.noise_sd == 0.0:
            return actual.copy()
        if self._drawn >= self._noise.shape[1]:
            self._draw(_CHUNK)
        row = self._noise[:, self._drawn]
        self._drawn += 1
        return actual + row

    @property
    def actual(self) -> FloatArray:
        """The true joint positions, (B, N)."""
        return self._actual.copy()

    def step(self, command: ArrayLike) -> FloatArray:
        """Apply the joint commands (B, N); return the feedback (B, N)."""
        hand = self.template
        cmd = np.asarray(command, dtype=np.float64)
        if cmd.shape != (self.size, self.n_joints) or not np.all(np.isfinite(cmd)):
            raise ValueError(f"command: expected finite values of shape {(self.size, self.n_joints)}")
        self._commands[:-1] = self._commands[1:]
        self._commands[-1] = cmd
        servo = np.mean(self._commands[: hand.boxcar], axis=0)  # oldest boxcar commands, as the single hand
        beyond = (servo - self.contact) * hand.closing_direction > 0.0
        actual = np.where(beyond, self.contact, servo)
        actual = np.where(np.isnan(self._held), actual, self._held)
        self._actual = hand.joint_range.clip(actual)
        self._readings[:-1] = self._readings[1:]
        self._readings[-1] = self._sense(self._actual)
        return self._readings[0].copy()
