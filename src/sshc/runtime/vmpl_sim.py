"""A simulated vMPL: the limb side of MiniVIE's protocol, around one of the project's hands.

It receives 27-angle commands, steps the hand with the 20 hand angles (the arm angles are
echoed back as they were commanded) and sends percept datagrams (angle, velocity, torque per
joint; torque 0) back. Free-running (like Unity's vMPL) it steps at its own rate with the newest
command; in ``lockstep`` it steps once per command received and answers at once, which makes a
faster-than-real-time loop behave as the sampled simulation does. Commands of the wrong size,
non-finite or outside the joint limits are counted (and a command outside the limits is clipped).
"""

from __future__ import annotations

import math
import select
import threading
import time
from collections import deque
from typing import Any

import numpy as np

from sshc._validate import FloatArray
from sshc.runtime.protocols import PacketCounts
from sshc.runtime.udp import DecodeError, UdpEndpoint
from sshc.runtime.vmpl import decode_command, encode_percepts, mpl_limits_rad
from sshc.synergy.mpl import MPL_N_ARM_JOINTS

__all__ = ["VmplSimulator"]


class VmplSimulator:
    """The limb side of the vMPL protocol.

    Parameters
    ----------
    plant
        Reset, with ``step(command (20,)) -> feedback (20,)`` and ``actual``.
    first_feedback : array_like, shape (20,)
    listen : (host, port)
        Where commands arrive (127.0.0.1:25000; port 0 picks a free one).
    send_to : (host, port)
        Where percepts go (127.0.0.1:25001).
    rate_hz : float
        Step rate when free-running.
    lockstep : bool
        Step once per command received instead.
    history : int
        Keep the newest ``history`` (command, actual) pairs (0: none).
    """

    def __init__(
        self,
        plant: Any,
        first_feedback: FloatArray,
        *,
        listen: tuple[str, int] = ("127.0.0.1", 25000),
        send_to: tuple[str, int] = ("127.0.0.1", 25001),
        rate_hz: float = 50.0,
        lockstep: bool = False,
        history: int = 0,
        max_packets: int = 256,
    ) -> None:
        self.plant = plant
        self.endpoint = UdpEndpoint(listen, send_to, max_packets=max_packets, where="--listen")
        self.rate_hz = float(rate_hz)
        self.lockstep = lockstep
        self.lower, self.upper = mpl_limits_rad()
        self.feedback = np.asarray(first_feedback, dtype=np.float64).copy()
        self.arm: FloatArray = np.zeros(MPL_N_ARM_JOINTS)
        self.hand_command: FloatArray = np.asarray(plant.actual, dtype=np.float64).copy()
        self.counts = PacketCounts()
        self.out_of_limits = 0
        self.steps = 0
        self.silent = threading.Event()  # set: keep stepping, send nothing (a hand that went quiet)
        self.history: deque[tuple[FloatArray, FloatArray]] = deque(maxlen=max(history, 1))
        self.keep_history = history > 0

    @property
    def address(self) -> tuple[str, int]:
        return self.endpoint.address

    def _accept(self, packet: memoryview) -> bool:
        self.counts.received += 1
        try:
            q = decode_command(packet)
        except DecodeError as exc:
            self.counts.drop(exc.reason)
            return False
        self.counts.accepted += 1
        if np.any(q < self.lower - 1e-6) or np.any(q > self.upper + 1e-6):
            self.out_of_limits += 1
        clipped: FloatArray = np.clip(q, self.lower, self.upper).astype(np.float64)
        self.arm = clipped[:MPL_N_ARM_JOINTS].copy()
        self.hand_command = clipped[MPL_N_ARM_JOINTS:].copy()
        return True

    def step(self) -> None:
        """Step the hand once with the newest command and send the percepts (unless silent)."""
        previous = self.feedback
        self.feedback = np.asarray(self.plant.step(self.hand_command), dtype=np.float64)
        self.steps += 1
        if self.keep_history:
            self.history.append((self.hand_command.copy(), np.asarray(self.plant.actual, dtype=np.float64)))
        if self.silent.is_set():
            return
        angles = np.concatenate([self.arm, self.feedback])
        velocity = np.concatenate([np.zeros(MPL_N_ARM_JOINTS), (self.feedback - previous) * self.rate_hz])
        self.endpoint.send(encode_percepts(angles, velocity))

    def poll(self) -> int:
        """Read the queued commands; in lockstep step once per valid one (oldest first)."""
        packets = self.endpoint.drain()
        if not self.lockstep:
            # newest first: the newest valid one is the command, the older ones superseded
            for i, p in enumerate(packets):
                if self._accept(p):
                    self.counts.superseded += len(packets) - i - 1
                    self.counts.received += len(packets) - i - 1
                    return 1
            return 0
        n = 0
        for p in reversed(packets):
            if self._accept(p):
                self.step()
                n += 1
        return n

    def run(self, stop: threading.Event, duration_s: float = 0.0) -> None:
        """Serve until ``stop`` is set (or ``duration_s`` > 0 has passed)."""
        t0 = time.perf_counter()
        end = t0 + duration_s if duration_s > 0 else math.inf
        period = 1.0 / self.rate_hz
        k = 0
        while not stop.is_set() and time.perf_counter() < end:
            if self.lockstep:
                select.select([self.endpoint.fileno()], [], [], 0.05)
                self.poll()
                continue
            self.poll()
            self.step()
            k += 1
            delay = t0 + k * period - time.perf_counter()
            if delay > 0:
                stop.wait(delay)
            else:
                k = math.floor((time.perf_counter() - t0) / period)

    def close(self) -> None:
        self.endpoint.close()
