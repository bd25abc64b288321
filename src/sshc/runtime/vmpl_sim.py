"""A simulated vMPL: the limb side of MiniVIE's protocol, around one of the project's hands.

It receives 27-angle commands, steps the hand with the 20 hand angles (the arm angles are
echoed back as they were commanded) and sends percept datagrams (angle, velocity, torque per
joint; torque 0) back. Free-running (like Unity's vMPL) it steps at its own rate with the newest
command; in ``lockstep`` it steps once per command received and answers at once, which makes a
faster-than-real-time loop behave as the sampled simulation does. Commands of the wrong size,
non-finite or outside the joint limits are counted (and a command outside the limits is clipped).
A schedule of silences (windows in seconds from an origin: the first step, the first datagram on
the command port, or a given Unix time) makes it keep stepping but send nothing, as a hand that
goes quiet; :meth:`VmplSimulator.summary` says what it received and sent.
"""

from __future__ import annotations

import math
import select
import threading
import time
from collections import deque
from collections.abc import Sequence
from typing import Any

import numpy as np

from sshc._validate import FloatArray
from sshc.runtime.protocols import PacketCounts
from sshc.runtime.udp import DecodeError, UdpEndpoint
from sshc.runtime.vmpl import decode_command, encode_percepts, mpl_limits_rad
from sshc.synergy.mpl import MPL_N_ARM_JOINTS

__all__ = ["ORIGINS", "VmplSimulator", "in_windows"]

#: Where a silence schedule's seconds count from, besides a Unix time (a float): the first step,
#: or the first datagram on the command port (the controller's first command).
ORIGINS = ("step", "command")


def in_windows(t: float, windows: Sequence[tuple[float, float]]) -> bool:
    """Whether ``t`` lies in one of the half-open windows ``[start, end)``."""
    return any(start <= t < end for start, end in windows)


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
    silences : sequence of (start, end)
        Send no percepts in these windows, s from ``origin`` (it still steps).
    origin : {"step", "command"} or float
        Where the windows count from: the first step, the arrival of the first datagram on the
        command port, or this Unix time (``time.time()``, s).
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
        silences: Sequence[tuple[float, float]] = (),
        origin: str | float = "step",
    ) -> None:
        if isinstance(origin, str) and origin not in ORIGINS:
            raise ValueError(f"origin: expected one of {ORIGINS} or a Unix time, got {origin!r}")
        if not isinstance(origin, str) and not math.isfinite(origin):
            raise ValueError(f"origin: a Unix time must be finite, got {origin!r}")
        for start, end in silences:
            if not (math.isfinite(start) and math.isfinite(end) and 0 <= start < end):
                raise ValueError(f"silences: expected 0 <= start < end (finite), got ({start}, {end})")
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
        self.percepts_sent = 0
        self.silent_steps = 0
        self.silent = threading.Event()  # set: keep stepping, send nothing (a hand that went quiet)
        self.silences = tuple((float(a), float(b)) for a, b in silences)
        self.origin_mode = origin if isinstance(origin, str) else "time"
        #: The schedule's origin on ``time.perf_counter`` (None until known).
        self.origin: float | None = (
            None if isinstance(origin, str) else time.perf_counter() + float(origin) - time.time()
        )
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

    def quiet(self, now: float) -> bool:
        """Whether percepts are withheld at ``now`` (``time.perf_counter``): :attr:`silent` is
        set or ``now`` is in a scheduled silence."""
        if self.silent.is_set():
            return True
        return self.origin is not None and in_windows(now - self.origin, self.silences)

    def summary(self) -> dict[str, Any]:
        """Steps, command counts, commands outside the limits, percepts sent and withheld."""
        return {
            "steps": self.steps,
            "commands": self.counts.as_dict(),
            "out_of_limits": self.out_of_limits,
            "percepts_sent": self.percepts_sent,
            "silent_steps": self.silent_steps,
            "send_errors": self.endpoint.send_errors,
        }

    def step(self) -> None:
        """Step the hand once with the newest command and send the percepts (unless quiet)."""
        now = time.perf_counter()
        if self.origin is None and self.origin_mode == "step":
            self.origin = now
        previous = self.feedback
        self.feedback = np.asarray(self.plant.step(self.hand_command), dtype=np.float64)
        self.steps += 1
        if self.keep_history:
            self.history.append((self.hand_command.copy(), np.asarray(self.plant.actual, dtype=np.float64)))
        if self.quiet(now):
            self.silent_steps += 1
            return
        angles = np.concatenate([self.arm, self.feedback])
        velocity = np.concatenate([np.zeros(MPL_N_ARM_JOINTS), (self.feedback - previous) * self.rate_hz])
        if self.endpoint.send(encode_percepts(angles, velocity)):
            self.percepts_sent += 1

    def poll(self) -> int:
        """Read the queued commands; in lockstep step once per valid one (oldest first)."""
        packets = self.endpoint.drain()
        if packets and self.origin is None and self.origin_mode == "command":
            self.origin = time.perf_counter()  # at the latest; run() notes the arrival itself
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
                self._wait_command(0.05)
                self.poll()
                continue
            self.poll()
            self.step()
            k += 1
            delay = t0 + k * period - time.perf_counter()
            if delay > 0:
                delay = t0 + k * period - self._wait_command(delay)
                if delay > 0:
                    stop.wait(delay)
            else:
                k = math.floor((time.perf_counter() - t0) / period)

    def _wait_command(self, timeout: float) -> float:
        """Wait up to ``timeout`` s for a datagram (not reading it); while the origin waits for
        the first command, its arrival is the origin. Returns the time waited until."""
        waiting = self.origin is None and self.origin_mode == "command"
        readable = (waiting or self.lockstep) and select.select([self.endpoint.fileno()], [], [], timeout)[0]
        if readable and waiting:
            self.origin = time.perf_counter()
        return time.perf_counter()

    def close(self) -> None:
        self.endpoint.close()
