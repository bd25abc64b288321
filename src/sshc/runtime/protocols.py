"""The two ends of the loop: a command source and a hand link. A new device is one small class.

Both are polled once per tick and must return at once (no blocking on a silent peer). Values a
device could not supply, or supplied too long ago, are NaN: the controller treats NaN as missing.
Every packet a device receives is counted once: accepted (decoded and valid), dropped (with a
reason) or superseded (a newer packet of the same drain was used instead).
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

from sshc._validate import FloatArray

__all__ = ["CommandSource", "HandLink", "PacketCounts"]


@dataclass
class PacketCounts:
    """What a device received: ``received == accepted + superseded + sum(dropped.values())``."""

    received: int = 0
    accepted: int = 0
    superseded: int = 0
    dropped: Counter[str] = field(default_factory=Counter)
    stale_ticks: int = 0

    def drop(self, reason: str, n: int = 1) -> None:
        """Count ``n`` packets dropped for ``reason`` (a short key such as ``"size"``)."""
        self.dropped[reason] += n

    @property
    def n_dropped(self) -> int:
        return sum(self.dropped.values())

    def as_dict(self) -> dict[str, int]:
        out = {
            "received": self.received,
            "accepted": self.accepted,
            "superseded": self.superseded,
            "dropped": self.n_dropped,
            "stale_ticks": self.stale_ticks,
        }
        out |= {f"dropped_{k}": v for k, v in sorted(self.dropped.items())}
        return out


@runtime_checkable
class CommandSource(Protocol):
    """The user's velocity command in control space."""

    n_controls: int
    counts: PacketCounts

    def read(self, now: float) -> FloatArray:
        """The newest command ``(M,)`` at monotonic time ``now`` (s); NaN where missing or stale."""
        ...

    def close(self) -> None: ...


@runtime_checkable
class HandLink(Protocol):
    """A hand that takes joint commands and returns joint feedback (both ``(N,)``, radians)."""

    n_joints: int
    counts: PacketCounts

    def read(self, now: float) -> FloatArray:
        """The newest feedback ``(N,)`` at monotonic time ``now`` (s); NaN where missing or stale."""
        ...

    def send(self, command: FloatArray) -> None:
        """Send the joint command ``(N,)`` (finite, within the joint limits)."""
        ...

    def close(self) -> None: ...
