"""A session's peers in their own processes: small scripts and ``sshc vmpl-sim``, always ended.

:class:`Peers` starts them and ends every one when its ``with`` block is left, however it is
left; :func:`wait_heard` waits, with a timeout and a one-line error, until each has sent a first
datagram. ``sshc vmpl-sim`` runs in a child of a fork server that imported the package once
(``multiprocessing``'s ``forkserver``), so that each start costs a fork, not a new interpreter
importing numpy, scipy and the package again; it is the same command line entry, with its
stdout and stderr sent back when it exits.
"""

from __future__ import annotations

import contextlib
import io
import multiprocessing
import select
import subprocess
import sys
import time
from collections.abc import Sequence
from multiprocessing.connection import Connection
from multiprocessing.context import BaseContext
from typing import IO, Protocol

__all__ = ["Peer", "Peers", "ScriptPeer", "VmplPeer", "wait_heard"]

#: Imported once by the fork server, before it forks the first ``sshc vmpl-sim``.
PRELOAD = ("sshc.cli.vmpl_sim", "sshc.runtime.config", "sshc.runtime.plants", "sshc.runtime.vmpl_sim")


class Peer(Protocol):
    """What a session needs of a peer process."""

    name: str

    def poll(self) -> int | None:
        """Its exit status, or None while it runs."""

    def end(self, timeout: float = 10.0) -> tuple[str, str]:
        """Stop it (SIGTERM, SIGKILL after ``timeout`` s) and return its stdout and stderr."""


class ScriptPeer:
    """``python -c SCRIPT ARGS...`` with a pipe to its stdin and, if asked, from its stdout."""

    def __init__(self, name: str, script: str, args: Sequence[str], *, stdout: bool = False) -> None:
        self.name = name
        self.proc = subprocess.Popen(
            [sys.executable, "-c", script, *args],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE if stdout else subprocess.DEVNULL,
            stderr=subprocess.PIPE,
            text=True,
        )
        self._ended: tuple[str, str] | None = None

    def poll(self) -> int | None:
        return self.proc.poll()

    def tell(self, line: str) -> None:
        """Write ``line`` and a newline to its stdin."""
        stdin: IO[str] | None = self.proc.stdin
        if stdin is None:
            raise RuntimeError(f"{self.name}: no stdin")
        stdin.write(line + "\n")
        stdin.flush()

    def wait(self, timeout: float) -> tuple[str, str]:
        """Wait up to ``timeout`` s for it to exit by itself (then end it); stdout and stderr."""
        with contextlib.suppress(subprocess.TimeoutExpired):
            self.proc.wait(timeout)
        return self.end()

    def end(self, timeout: float = 10.0) -> tuple[str, str]:
        if self._ended is None:
            if self.proc.poll() is None:
                self.proc.terminate()
            try:
                out, err = self.proc.communicate(timeout=timeout)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                out, err = self.proc.communicate()
            self._ended = (out or "", err or "")
        return self._ended


def _vmpl_child(argv: list[str], conn: Connection) -> None:
    """In the child: ``sshc vmpl-sim ARGV``; its exit status, stdout and stderr go to ``conn``."""
    from sshc.cli.vmpl_sim import main

    out, err = io.StringIO(), io.StringIO()
    sys.stdout, sys.stderr = out, err
    status: object = 1
    try:
        status = main(argv)
    except SystemExit as exc:  # argparse's errors
        status = exc.code
    finally:
        conn.send((status, out.getvalue(), err.getvalue()))
        conn.close()


class VmplPeer:
    """``sshc vmpl-sim ARGV`` in a child of the fork server (started on first use)."""

    def __init__(self, argv: Sequence[str], name: str = "the simulated vMPL") -> None:
        # Where there is no fork server (Windows), a spawned child imports the package itself:
        # slower to start, the same child.
        ctx: BaseContext
        if "forkserver" in multiprocessing.get_all_start_methods():
            server = multiprocessing.get_context("forkserver")
            server.set_forkserver_preload(list(PRELOAD))  # no effect once the server runs
            ctx = server
        else:
            ctx = multiprocessing.get_context("spawn")
        self.name = name
        self._recv, send = ctx.Pipe(duplex=False)
        self.proc = ctx.Process(target=_vmpl_child, args=(list(argv), send), daemon=True)
        try:
            self.proc.start()
        finally:
            send.close()
        self._ended: tuple[str, str] | None = None

    def poll(self) -> int | None:
        return self.proc.exitcode

    def end(self, timeout: float = 10.0) -> tuple[str, str]:
        if self._ended is None:
            if self.proc.exitcode is None:
                self.proc.terminate()
            got = None
            try:
                if self._recv.poll(timeout):
                    got = self._recv.recv()
            except (EOFError, OSError):
                got = None
            self.proc.join(timeout)
            if self.proc.exitcode is None:
                self.proc.kill()
                self.proc.join()
            self._recv.close()
            self._ended = (str(got[1]), str(got[2])) if got is not None else ("", "")
        return self._ended


class Peers:
    """The peer processes of one session; every one is ended when the ``with`` block is left."""

    def __init__(self) -> None:
        self.started: list[ScriptPeer | VmplPeer] = []

    def script(self, name: str, script: str, args: Sequence[str], *, stdout: bool = False) -> ScriptPeer:
        peer = ScriptPeer(name, script, args, stdout=stdout)
        self.started.append(peer)
        return peer

    def vmpl_sim(self, argv: Sequence[str]) -> VmplPeer:
        peer = VmplPeer(argv)
        self.started.append(peer)
        return peer

    def __enter__(self) -> Peers:
        return self

    def __exit__(self, *exc: object) -> None:
        for peer in self.started:
            peer.end()


def wait_heard(waits: Sequence[tuple[int, Peer, str]], timeout: float) -> None:
    """Wait until each socket (a file descriptor) has a datagram queued, without reading it.

    ``waits`` holds ``(fileno, peer, what)``: the socket, the peer that should send to it and
    what it should send. A ``RuntimeError`` names what did not come within ``timeout`` s, or the
    peer that exited first (with the last line of its stderr).
    """
    end = time.monotonic() + timeout
    pending = {fileno: (peer, what) for fileno, peer, what in waits}
    while pending:
        for peer, what in pending.values():
            status = peer.poll()
            if status is not None:
                err = peer.end()[1].strip().splitlines()
                raise RuntimeError(
                    f"no {what}: {peer.name} exited with status {status}" + (f" ({err[-1]})" if err else "")
                )
        left = end - time.monotonic()
        if left <= 0:
            raise RuntimeError(f"no {', '.join(w for _, w in pending.values())} within {timeout:g} s")
        for fileno in select.select(list(pending), [], [], min(left, 0.1))[0]:
            del pending[fileno]
