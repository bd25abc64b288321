"""LibEMG's online regressor stream: UDP datagrams of UTF-8 text.

Each datagram is the prediction array as numpy's ``str()`` prints it, a space, the sender's
timestamp and a newline, e.g. ``"[ 0.12 -0.5 ] 1734400000.123\\n"``. numpy may wrap a long array
over several lines and print numbers in exponent notation; a ``(1, K)`` array prints with double
brackets. LibEMG sends to 127.0.0.1:12346 by default.
"""

from __future__ import annotations

import math
import re

import numpy as np

from sshc._validate import FloatArray
from sshc.runtime.mapping import CommandMap
from sshc.runtime.protocols import PacketCounts
from sshc.runtime.udp import DecodeError, UdpEndpoint, newest_valid

__all__ = ["DEFAULT_ADDRESS", "LibEmgSource", "parse_libemg"]

DEFAULT_ADDRESS = ("127.0.0.1", 12346)
#: Longest datagram accepted, bytes.
MAX_TEXT = 2048
_NUMBER = re.compile(r"[+-]?(?:(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?|nan|inf)")


def _number(token: str, what: str) -> float:
    if not _NUMBER.fullmatch(token):
        raise DecodeError("format", f"libemg: {what} {token[:20]!r} is not a number")
    return float(token)


def parse_libemg(data: bytes | memoryview, n_outputs: int) -> tuple[FloatArray, float]:
    """The predictions ``(n_outputs,)`` and the timestamp of one datagram.

    Raises
    ------
    DecodeError
        ``size`` (empty or longer than :data:`MAX_TEXT`), ``utf8``, ``format`` (not
        ``[numbers] timestamp``), ``length`` (not ``n_outputs`` values) or ``nonfinite``.
    """
    if not 0 < len(data) <= MAX_TEXT:
        raise DecodeError("size", f"libemg: {len(data)} bytes, expected 1..{MAX_TEXT}")
    try:
        text = bytes(data).decode("utf-8").strip()
    except UnicodeDecodeError:
        raise DecodeError("utf8", "libemg: not UTF-8 text") from None
    close = text.rfind("]")
    if not text.startswith("[") or close < 0:
        raise DecodeError("format", "libemg: expected '[values] timestamp'")
    inner, rest = text[1:close], text[close + 1 :].split()
    if inner.startswith("["):  # a (1, K) array: one inner row only
        if not inner.endswith("]") or "[" in inner[1:] or "]" in inner[:-1]:
            raise DecodeError("format", "libemg: only a single row of predictions is accepted")
        inner = inner[1:-1]
    if "[" in inner or "]" in inner:
        raise DecodeError("format", "libemg: nested brackets")
    if len(rest) != 1:
        raise DecodeError("format", "libemg: expected one timestamp after the array")
    values = np.array([_number(t, "value") for t in inner.split()], dtype=np.float64)
    stamp = _number(rest[0], "timestamp")
    if values.shape != (n_outputs,):
        raise DecodeError("length", f"libemg: {values.size} values, expected {n_outputs}")
    if not (np.all(np.isfinite(values)) and math.isfinite(stamp)):
        raise DecodeError("nonfinite", "libemg: non-finite value or timestamp")
    return values, stamp


class LibEmgSource:
    """Listens for LibEMG's predictions; the newest one, mapped, is the command for ``hold_s``.

    Parameters
    ----------
    mapping : CommandMap
        Decoder outputs to control-space velocities.
    bind : (host, port)
        Where LibEMG sends (127.0.0.1:12346); port 0 picks a free port.
    hold_s : float
        A prediction is used for this long after it arrived; then the command is missing (NaN)
        and the controller's watchdog takes over.
    max_packets : int
        Most datagrams read per tick.
    """

    def __init__(
        self,
        mapping: CommandMap,
        bind: tuple[str, int] = DEFAULT_ADDRESS,
        *,
        hold_s: float = 0.05,
        max_packets: int = 256,
    ) -> None:
        self.mapping = mapping
        self.n_controls = mapping.n_controls
        self.endpoint = UdpEndpoint(bind, max_packets=max_packets, where="source.listen")
        self.hold_s = float(hold_s)
        self.counts = PacketCounts()
        self.timestamp = math.nan
        self._command = np.full(self.n_controls, math.nan)
        self._received_at = -math.inf

    @property
    def address(self) -> tuple[str, int]:
        return self.endpoint.address

    def _decode(self, packet: memoryview) -> tuple[FloatArray, float]:
        return parse_libemg(packet, self.mapping.n_outputs)

    def read(self, now: float) -> FloatArray:
        got = newest_valid(self.endpoint.drain(), self._decode, self.counts)
        if got is not None:
            self._command = self.mapping.apply(got[0])
            self.timestamp = got[1]
            self._received_at = now
        if now - self._received_at > self.hold_s:
            self.counts.stale_ticks += 1
            return np.full(self.n_controls, math.nan)
        return self._command.copy()

    def close(self) -> None:
        self.endpoint.close()
