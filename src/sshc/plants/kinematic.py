"""The paper's kinematic hand (Section II-B 1), generalised to N one-DoF joints.

Per sample:

1. the joint command passes through a causal box-car of ``boxcar`` samples (7 in the paper;
   group delay 3 samples, the paper's ``d_c = 3``) and an optional extra pure delay;
2. each joint stops at its object contact position when closing (the slot object) and then
   no longer follows the command further into the object; joints held by a perturbation sit
   at the held position; everything stays within the joint range;
3. the feedback is the actual position plus Gaussian noise, delayed so that the controller
   reading it at sample k sees the actual position of sample ``k - d_f``.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike

from sshc._validate import FloatArray, as_nonnegative_int, as_positive, as_vector
from sshc.synergy.base import Box

__all__ = ["KinematicHand", "paper_hand"]


class KinematicHand:
    """A hand whose joints follow the command through a box-car servo.

    Parameters
    ----------
    open_posture : array_like, shape (N,)
        Posture at reset, unless ``reset`` is given another.
    closing_direction : array_like, shape (N,)
        +1 where closing increases the angle, -1 where it decreases it.
    joint_range : Box
        Mechanical range of each joint.
    noise_sd : float
        Standard deviation of the additive Gaussian feedback noise.
    dt : float
        Sample interval, s.
    boxcar : int
        Length of the servo's causal box-car filter, samples.
    extra_delay : int
        Pure servo delay added after the box-car, samples.
    feedback_delay : int
        ``d_f`` >= 1: feedback read at sample k shows the actual position of sample k - d_f.
    contact : array_like of shape (N,), optional
        Where each joint meets the object when closing (NaN: that joint touches nothing).
    joint_names : sequence of str, optional
    """

    def __init__(
        self,
        open_posture: ArrayLike,
        closing_direction: ArrayLike,
        joint_range: Box,
        *,
        noise_sd: float = 0.0,
        dt: float = 0.02,
        boxcar: int = 7,
        extra_delay: int = 0,
        feedback_delay: int = 1,
        contact: ArrayLike | None = None,
        joint_names: Sequence[str] | None = None,
    ) -> None:
        self.open_posture = as_vector("open_posture", open_posture)
        self.n_joints = int(self.open_posture.shape[0])
        n = self.n_joints
        direction = as_vector("closing_direction", closing_direction, n)
        if not np.all(np.isin(direction, (-1.0, 1.0))):
            raise ValueError("closing_direction: every entry must be +1 or -1")
        self.closing_direction = direction
        if joint_range.dim != n:
            raise ValueError(f"joint_range: has {joint_range.dim} coordinates, expected {n}")
        self.joint_range = joint_range
        self.noise_sd = float(noise_sd)
        if not np.isfinite(self.noise_sd) or self.noise_sd < 0:
            raise ValueError(f"noise_sd: must be finite and >= 0, got {noise_sd!r}")
        self.dt = as_positive("dt", dt)
        self.boxcar = as_nonnegative_int("boxcar", boxcar)
        if self.boxcar < 1:
            raise ValueError("boxcar: must be >= 1 sample")
        self.extra_delay = as_nonnegative_int("extra_delay", extra_delay)
        self.feedback_delay = as_nonnegative_int("feedback_delay", feedback_delay)
        if self.feedback_delay < 1:
            raise ValueError("feedback_delay: must be >= 1 (the loop itself takes one sample)")
        self.joint_names = tuple(joint_names) if joint_names is not None else tuple(f"q{i}" for i in range(n))
        self.contact = self._check_contact(contact)
        self._held = np.full(n, np.nan)
        self._rng = np.random.default_rng(0)
        self.reset(seed=0)

    def _check_contact(self, contact: ArrayLike | None) -> FloatArray:
        if contact is None:
            return np.full(self.n_joints, np.nan)
        return as_vector("contact", contact, self.n_joints, finite=False)

    # -- scenario controls ---------------------------------------------------------------
    def set_object(self, contact: ArrayLike | None) -> None:
        """Place an object: per-joint contact positions (NaN for none), or ``None`` to remove it."""
        self.contact = self._check_contact(contact)

    def hold(self, joints: Sequence[int], positions: ArrayLike) -> None:
        """Hold ``joints`` at ``positions`` (an external push) until :meth:`release`."""
        pos = as_vector("positions", positions, len(joints))
        for j, value in zip(joints, pos, strict=True):
            if not 0 <= j < self.n_joints:
                raise ValueError(f"joints: index {j} outside 0..{self.n_joints - 1}")
            self._held[j] = value

    def release(self) -> None:
        """Let every held joint follow its servo again."""
        self._held[:] = np.nan

    # -- plant contract ------------------------------------------------------------------
    def reset(
        self, *, seed: int | np.random.Generator | None = None, posture: ArrayLike | None = None
    ) -> FloatArray:
        """Start at rest at ``posture`` (default the open posture); return the first feedback."""
        if seed is not None:
            self._rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
        start = self.open_posture if posture is None else as_vector("posture", posture, self.n_joints)
        start = self.joint_range.clip(start)
        self._commands: deque[FloatArray] = deque(
            [start.copy() for _ in range(self.boxcar + self.extra_delay)],
            maxlen=self.boxcar + self.extra_delay,
        )
        self._held[:] = np.nan
        self._actual = start.copy()
        self._readings: deque[FloatArray] = deque(maxlen=self.feedback_delay)
        for _ in range(self.feedback_delay):
            self._readings.append(self._sense(start))
        return self._readings[0].copy()

    def _sense(self, actual: FloatArray) -> FloatArray:
        if self.noise_sd == 0.0:
            return actual.copy()
        return actual + self._rng.normal(0.0, self.noise_sd, self.n_joints)

    @property
    def actual(self) -> FloatArray:
        return self._actual.copy()

    def step(self, command: ArrayLike) -> FloatArray:
        cmd = as_vector("command", command, self.n_joints)
        self._commands.append(cmd)
        window = list(self._commands)[: self.boxcar]  # oldest boxcar commands = extra pure delay
        servo = np.add.reduce(np.array(window), axis=0) / len(window)  # np.mean's sum and division
        # The object stops a closing joint at its contact position: beyond it means
        # (position - contact) * direction > 0.
        beyond = (servo - self.contact) * self.closing_direction > 0.0
        actual = np.where(beyond, self.contact, servo)
        actual = np.where(np.isnan(self._held), actual, self._held)
        self._actual = self.joint_range.clip(actual)
        self._readings.append(self._sense(self._actual))
        return self._readings[0].copy()


def paper_hand(
    *,
    noise_sd: float = float(np.sqrt(0.3)),
    slot_object: bool = True,
    extra_delay: int = 0,
) -> KinematicHand:
    """The paper's three-finger hand (middle, index, thumb) with the slot object of Fig. 1.

    Fingers in ``[-1, 1]``; open ``(1, 1, -1)``; closing moves toward 0; object limits
    ``(0.6, 0.1, -0.1)``; 20 ms samples; feedback noise variance 0.3 by default (the paper's
    ``N(0, 0.3)`` read as a covariance, as in Eq. 4); 1-sample feedback delay.
    """
    return KinematicHand(
        open_posture=[1.0, 1.0, -1.0],
        closing_direction=[-1.0, -1.0, 1.0],
        joint_range=Box.uniform(3, -1.0, 1.0),
        noise_sd=noise_sd,
        dt=0.02,
        boxcar=7,
        extra_delay=extra_delay,
        feedback_delay=1,
        contact=[0.6, 0.1, -0.1] if slot_object else None,
        joint_names=("middle", "index", "thumb"),
    )
