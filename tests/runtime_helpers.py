"""Helpers of the runtime tests: the data path, a config on ephemeral ports, socket utilities."""

from __future__ import annotations

import select
import socket
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from sshc.runtime.config import RuntimeConfig, default_config, override

DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data"
ROC = DATA / "mpl_gen3_roc.xml"


def free_port() -> int:
    """A UDP port free on loopback now (bound and released)."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def config(**changes: object) -> RuntimeConfig:
    """The defaults with the data's ROC file and ``changes`` (``section__key=value``)."""
    base = {"synergy.file": str(ROC), "loop.status": False}
    return override(default_config(), base | {k.replace("__", "."): v for k, v in changes.items()})


def wait_for(predicate: Callable[[], bool], timeout: float = 2.0) -> bool:
    """Poll ``predicate`` until true or ``timeout`` s passed."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if predicate():
            return True
        time.sleep(0.002)
    return predicate()


def wait_readable(fileno: int, timeout: float = 1.0) -> bool:
    return bool(select.select([fileno], [], [], timeout)[0])


class Sink:
    """A UDP socket that collects every datagram sent to it."""

    def __init__(self) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.setblocking(False)
        self.packets: list[bytes] = []

    @property
    def address(self) -> tuple[str, int]:
        return ("127.0.0.1", int(self.sock.getsockname()[1]))

    def collect(self, timeout: float = 0.2) -> list[bytes]:
        while wait_readable(self.sock.fileno(), timeout):
            try:
                self.packets.append(self.sock.recv(65536))
            except BlockingIOError:
                break
            timeout = 0.01
        return self.packets

    def commands(self) -> np.ndarray:
        """The collected vMPL commands as ``(K, 27)`` float64."""
        return np.array([np.frombuffer(p, dtype="<f4") for p in self.collect()], dtype=np.float64).reshape(
            -1, 27
        )

    def close(self) -> None:
        self.sock.close()


def sender() -> socket.socket:
    return socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
