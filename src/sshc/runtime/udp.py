"""Non-blocking UDP endpoints that keep only the newest datagram.

The kernel's receive buffer is set small (``rcvbuf`` bytes), so a flood of packets fills it and
the kernel drops the rest: memory stays bounded. Each :meth:`UdpEndpoint.drain` reads at most
``max_packets`` datagrams into one preallocated buffer per slot and returns them newest first, so
a caller can decode from the newest back until one is valid.
"""

from __future__ import annotations

import select
import socket
from collections.abc import Callable
from typing import TypeVar

from sshc.runtime.protocols import PacketCounts

__all__ = ["DecodeError", "UdpEndpoint", "newest_valid", "parse_address"]

T = TypeVar("T")


class DecodeError(ValueError):
    """A datagram that is not of the expected size or format; ``reason`` is the drop-count key."""

    def __init__(self, reason: str, message: str) -> None:
        super().__init__(message)
        self.reason = reason


#: Largest datagram kept; longer ones are truncated by the kernel and dropped as ``"size"``.
MAX_DATAGRAM = 4096


def parse_address(text: str, where: str) -> tuple[str, int]:
    """``"host:port"`` as ``(host, port)``; a ``ValueError`` names ``where``."""
    host, sep, port = str(text).rpartition(":")
    if not sep or not host:
        raise ValueError(f"{where}: expected 'host:port', got {text!r}")
    try:
        number = int(port)
    except ValueError:
        raise ValueError(f"{where}: port {port!r} is not a whole number") from None
    if not 0 <= number <= 65535:
        raise ValueError(f"{where}: port {number} outside 0..65535")
    return host, number


class UdpEndpoint:
    """A UDP socket bound to ``bind`` (port 0: an ephemeral port), sending to ``peer``.

    Parameters
    ----------
    bind : (host, port) or None
        Where to listen; ``None`` for a send-only socket.
    peer : (host, port) or None
        Default destination of :meth:`send`.
    max_packets : int
        Most datagrams read per :meth:`drain`.
    rcvbuf : int
        Kernel receive buffer, bytes (the kernel may round it).
    where : str
        The configuration key named if binding fails (a ``ValueError``).
    """

    def __init__(
        self,
        bind: tuple[str, int] | None,
        peer: tuple[str, int] | None = None,
        *,
        max_packets: int = 256,
        rcvbuf: int = 1 << 16,
        where: str = "bind",
    ) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, rcvbuf)
            if bind is not None:
                self.sock.bind(bind)
            self.sock.setblocking(False)
        except OSError as exc:
            self.sock.close()
            place = f"{bind[0]}:{bind[1]}" if bind is not None else "a socket"
            raise ValueError(f"{where}: cannot listen on {place} ({exc.strerror})") from None
        self.peer = peer
        self.max_packets = int(max_packets)
        self._buffers = [bytearray(MAX_DATAGRAM + 1) for _ in range(self.max_packets)]
        self._views = [memoryview(b) for b in self._buffers]
        self._poll = select.poll()
        self._poll.register(self.sock, select.POLLIN)
        self.send_errors = 0

    @property
    def address(self) -> tuple[str, int]:
        """The bound ``(host, port)``."""
        host, port = self.sock.getsockname()[:2]
        return str(host), int(port)

    def fileno(self) -> int:
        return self.sock.fileno()

    def drain(self) -> list[memoryview]:
        """Read what is queued (at most ``max_packets``); return the datagrams newest first.

        The views are valid until the next :meth:`drain`.
        """
        if not self._poll.poll(0):  # nothing queued: no read, no exception
            return []
        sizes: list[int] = []
        recv = self.sock.recv_into
        for view in self._views:
            try:
                n = recv(view)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:  # e.g. ICMP port unreachable reported on a connected socket
                continue
            sizes.append(n)
        return [self._views[i][: sizes[i]] for i in range(len(sizes) - 1, -1, -1)]

    def kernel_drops(self) -> int | None:
        """Datagrams the kernel dropped for this socket (its receive buffer was full), from
        ``/proc/net/udp``; None where that is not available."""
        try:
            port = self.address[1]
            with open("/proc/net/udp", encoding="ascii") as fh:
                rows = fh.read().splitlines()[1:]
        except (OSError, ValueError):
            return None
        for row in rows:
            fields = row.split()
            if len(fields) > 12 and int(fields[1].rsplit(":", 1)[1], 16) == port:
                return int(fields[-1])
        return None

    def send(self, payload: bytes, peer: tuple[str, int] | None = None) -> bool:
        """Send without blocking; False (and counted) if the kernel refused it."""
        target = peer if peer is not None else self.peer
        if target is None:
            return False
        try:
            self.sock.sendto(payload, target)
        except OSError:
            self.send_errors += 1
            return False
        return True

    def close(self) -> None:
        self.sock.close()


def newest_valid(
    packets: list[memoryview], decode: Callable[[memoryview], T], counts: PacketCounts
) -> T | None:
    """Decode ``packets`` (newest first) until one is valid; count every packet exactly once.

    Packets newer than the valid one that failed are dropped under their :class:`DecodeError`
    reason (any other exception from ``decode`` counts as ``"error"``); older ones are superseded.
    Returns the decoded value, or None if none was valid.
    """
    counts.received += len(packets)
    for i, packet in enumerate(packets):
        try:
            value = decode(packet)
        except DecodeError as exc:
            counts.drop(exc.reason)
            continue
        except Exception:  # a decoder bug must not stop the loop
            counts.drop("error")
            continue
        counts.accepted += 1
        counts.superseded += len(packets) - i - 1
        return value
    return None
