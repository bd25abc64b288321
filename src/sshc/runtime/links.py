"""Hand links: the vMPL over UDP (controller side) and an in-process plant.

:class:`VmplLink` sends the 27-joint command (the arm held at ``arm_posture``, then the hand) and
reads the newest percept datagram each tick; feedback older than ``stale_s`` is NaN (missing).
:class:`PlantLink` steps one of the project's plants (kinematic or MuJoCo) in process: the same
loop without sockets, for tests and demos.
"""

from __future__ import annotations

import math
from typing import Protocol

import numpy as np
from numpy.typing import ArrayLike

from sshc._validate import FloatArray
from sshc.runtime.protocols import PacketCounts
from sshc.runtime.udp import UdpEndpoint, newest_valid
from sshc.runtime.vmpl import N_MPL_JOINTS, Percepts, decode_percepts, encode_command, mpl_limits_rad
from sshc.synergy.mpl import MPL_N_ARM_JOINTS, MPL_N_HAND_JOINTS

__all__ = ["PlantLink", "SteppablePlant", "VmplLink", "guard_command"]


def guard_command(q: FloatArray, fallback: FloatArray, lower: FloatArray, upper: FloatArray) -> FloatArray:
    """``q`` with non-finite entries replaced by ``fallback`` and everything clipped to the limits."""
    safe = q if np.isfinite(q).all() else np.where(np.isfinite(q), q, fallback)
    return np.clip(safe, lower, upper)


class VmplLink:
    """The controller side of MiniVIE's vMPL protocol.

    Parameters
    ----------
    command_to : (host, port)
        Where the limb listens for commands (vMPL right arm: 127.0.0.1:25000).
    percepts_on : (host, port)
        Where to listen for percepts (right arm: 127.0.0.1:25001); port 0 picks a free port.
    arm_posture : array_like, shape (7,)
        Arm joint angles sent with every command, rad (clipped to the arm's limits).
    stale_s : float
        Feedback older than this is reported missing (NaN).
    max_packets : int
        Most datagrams read per tick.
    """

    n_joints = MPL_N_HAND_JOINTS

    def __init__(
        self,
        command_to: tuple[str, int],
        percepts_on: tuple[str, int],
        arm_posture: ArrayLike | None = None,
        *,
        stale_s: float = 0.1,
        max_packets: int = 256,
    ) -> None:
        self.endpoint = UdpEndpoint(
            percepts_on, command_to, max_packets=max_packets, where="link.percepts_on"
        )
        self.lower, self.upper = mpl_limits_rad()
        arm = np.zeros(MPL_N_ARM_JOINTS) if arm_posture is None else np.asarray(arm_posture, dtype=np.float64)
        if arm.shape != (MPL_N_ARM_JOINTS,) or not np.all(np.isfinite(arm)):
            raise ValueError(f"arm_posture: expected {MPL_N_ARM_JOINTS} finite angles")
        self.arm_posture = np.clip(arm, self.lower[:MPL_N_ARM_JOINTS], self.upper[:MPL_N_ARM_JOINTS])
        self.stale_s = float(stale_s)
        self.counts = PacketCounts()
        self.sent = 0
        self._feedback = np.full(self.n_joints, math.nan)
        self._received_at = -math.inf
        self.last_sent = np.clip(
            np.concatenate([self.arm_posture, np.zeros(self.n_joints)]), self.lower, self.upper
        )
        self.percepts: Percepts | None = None

    @property
    def address(self) -> tuple[str, int]:
        """Where percepts are received."""
        return self.endpoint.address

    def read(self, now: float) -> FloatArray:
        percepts = newest_valid(self.endpoint.drain(), decode_percepts, self.counts)
        if percepts is not None:
            self.percepts = percepts
            self._feedback = percepts.angles[MPL_N_ARM_JOINTS:N_MPL_JOINTS].copy()
            self._received_at = now
        if now - self._received_at > self.stale_s:
            self.counts.stale_ticks += 1
            return np.full(self.n_joints, math.nan)
        return self._feedback.copy()

    def send(self, command: FloatArray) -> None:
        full = np.concatenate([self.arm_posture, np.asarray(command, dtype=np.float64)])
        full = guard_command(full, self.last_sent, self.lower, self.upper)
        self.endpoint.send(encode_command(full))
        self.last_sent = full
        self.sent += 1

    def close(self) -> None:
        self.endpoint.close()


class SteppablePlant(Protocol):
    """What :class:`PlantLink` needs of a plant: ``step(command) -> feedback`` and ``actual``."""

    def step(self, command: ArrayLike) -> FloatArray: ...

    @property
    def actual(self) -> FloatArray: ...


class PlantLink:
    """An in-process plant behind the link protocol: each send steps it one sample.

    Parameters
    ----------
    plant : SteppablePlant
        Already reset (and with its object placed).
    first_feedback : array_like, shape (N,)
        What the plant's reset returned.
    """

    def __init__(self, plant: SteppablePlant, first_feedback: ArrayLike) -> None:
        self.plant = plant
        self._feedback = np.array(first_feedback, dtype=np.float64)
        self.n_joints = int(self._feedback.shape[0])
        self._pending: FloatArray | None = None
        self.counts = PacketCounts()
        self.sent = 0

    def read(self, now: float) -> FloatArray:
        self.counts.received += 1
        self.counts.accepted += 1
        return self._feedback.copy()

    def send(self, command: FloatArray) -> None:
        """Take the command; the plant steps in :meth:`advance`, after the tick's timing."""
        self._pending = np.array(command, dtype=np.float64)
        self.sent += 1

    def advance(self) -> None:
        """Step the plant with the command sent (the hand's own time, outside the loop's latency)."""
        pending = self._pending
        if pending is not None:
            self._feedback = np.array(self.plant.step(pending), dtype=np.float64)
            self._pending = None

    def close(self) -> None:
        pass
