"""Faults on the wire: the whole chain over loopback UDP with one fault injected.

The runtime (:class:`~sshc.runtime.libemg.LibEmgSource` -> the controller ->
:class:`~sshc.runtime.links.VmplLink`) runs in this process; its peers run in their own
processes, as a lab's decoder and hand do (:mod:`~sshc.runtime.peers`): a LibEMG-style sender
(``str(array) + " " + time`` at 50 Hz) and ``sshc vmpl-sim`` (free-running at 50 Hz). Faults:

* ``decoder-silent``: the sender stops for ``fault_s``;
* ``hand-silent``: the vMPL sends no percepts for ``fault_s`` (it still moves; ``--silent``);
* ``flood``: another process sends ``flood_packets`` datagrams within ``fault_s`` (bad text, NaN
  and huge predictions to the command port; wrong sizes, NaN and huge angles to the percept
  port);
* ``none``: nothing.

:func:`run_wire_fault` returns what the loop did; the session is recorded for inspection.
"""

from __future__ import annotations

import json
import math
import os
import socket
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from sshc.runtime.config import RuntimeConfig, build_controller, build_synergy, override, to_toml
from sshc.runtime.libemg import LibEmgSource
from sshc.runtime.links import VmplLink
from sshc.runtime.loop import Runtime
from sshc.runtime.mapping import CommandMap
from sshc.runtime.peers import Peer, Peers, ScriptPeer, VmplPeer, wait_heard
from sshc.runtime.recording import Recorder, Recording, read_recording
from sshc.runtime.timing import TimingSummary

__all__ = ["FAULTS", "PEER_RATE_HZ", "WireFaultResult", "rss_bytes", "run_wire_fault"]

FAULTS = ("none", "decoder-silent", "hand-silent", "flood")

#: The sender's and the simulated vMPL's rate, Hz (LibEMG's and the vMPL's usual 50 Hz).
PEER_RATE_HZ = 50.0

# argv: host port text quiet_from quiet_to rate; stdin: the session's start (time.time()).
# Sends ``text`` (numpy's str() of the prediction, made by the caller) and the time from its
# start (so that it can be seen to be up); the quiet window counts from the session's start.
# It stops by itself if its parent is gone.
_SENDER = r"""
import os, select, socket, sys, time
host, port, text = sys.argv[1], int(sys.argv[2]), sys.argv[3]
quiet, period = (float(sys.argv[4]), float(sys.argv[5])), 1.0 / float(sys.argv[6])
s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
start, t0, k, parent = None, time.perf_counter(), 0, os.getppid()
while os.getppid() == parent:
    if start is None and select.select([sys.stdin], [], [], 0)[0]:
        start = float(sys.stdin.readline())
    if start is None or not quiet[0] <= time.time() - start < quiet[1]:
        s.sendto((text + " " + str(time.time()) + "\n").encode(), (host, port))
    k += 1
    time.sleep(max(0.0, t0 + k * period - time.perf_counter()))
"""

# argv: host cmd_port fb_port n seconds from; stdin: the session's start (time.time()).
_FLOOD = r"""
import socket, struct, sys, time
host = sys.argv[1]
cmd_port, fb_port, n, seconds = int(sys.argv[2]), int(sys.argv[3]), int(sys.argv[4]), float(sys.argv[5])
begin = float(sys.stdin.readline()) + float(sys.argv[6])
s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
bad = [b"[ 0.1 0.2 ", b"\xff\xfe", b"[ nan ] 1.0\n", b"[ 1e308 ] 1.0\n", b"hello", b"[ 0.2 ] inf\n",
       struct.pack("<81f", *([float("nan")] * 81)), struct.pack("<81f", *([3e38] * 81)),
       b"\x00" * 323, b"\x01" * 700]
time.sleep(max(0.0, begin - time.time()))
burst, sent, t0 = 500, 0, time.perf_counter()
while sent < n:
    for i in range(min(burst, n - sent)):
        p = bad[(sent + i) % len(bad)]
        try:
            s.sendto(p, (host, cmd_port if len(p) < 100 else fb_port))
        except OSError:
            pass
    sent += min(burst, n - sent)
    lag = t0 + seconds * sent / n - time.perf_counter()
    if lag > 0:
        time.sleep(lag)
print(sent, time.perf_counter() - t0)
"""


def rss_bytes() -> int:
    """Resident memory of this process, bytes (Linux; 0 elsewhere)."""
    try:
        with open("/proc/self/statm") as fh:
            return int(fh.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")
    except (OSError, ValueError):
        return 0


class WireFaultResult(NamedTuple):
    """What the loop did through one fault; ticks counted from the start of the session."""

    fault: str
    timing: TimingSummary
    fault_ticks: tuple[int, int]  # first and last tick inside the fault
    watchdog_first_tick: int
    hold_ticks_in_fault: int
    stale_feedback_ticks: int
    source: dict[str, int]
    link: dict[str, int]
    sim_commands: dict[str, int]
    sim_out_of_limits: int
    flood_sent: int
    rss_growth: int
    errors: dict[str, int]
    recording: Recording
    flood_s: float = 0.0  # how long the flood took to send its packets, s


#: The simulated vMPL stops by itself this long after a session should have ended, s (it is
#: stopped before; this bounds its life if this process dies without ending it).
LIFETIME_MARGIN_S = 120.0

#: How long a session goes on after a late flood has ended, s: its last datagrams are read.
FLOOD_TAIL_S = 0.1


def _session_end(rt: Runtime, total_s: float, flood: ScriptPeer | None) -> Callable[[], bool]:
    """``until`` of the session: ``total_s`` has passed and the flood (if any) ended
    :data:`FLOOD_TAIL_S` ago."""
    ended = [math.inf if flood is not None else -math.inf]

    def done() -> bool:
        now = time.perf_counter()
        if now - rt.started < total_s:
            return False
        if flood is not None and ended[0] == math.inf and flood.poll() is not None:
            ended[0] = now
        return now >= ended[0] + FLOOD_TAIL_S

    return done


def _free_port() -> int:
    """A UDP port free on loopback now (bound and released)."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _sim_summary(sim: VmplPeer) -> dict[str, Any]:
    out, err = sim.end()
    lines = out.strip().splitlines()
    try:
        summary: dict[str, Any] = json.loads(lines[-1])
    except (IndexError, ValueError):
        tail = err.strip().splitlines()
        raise RuntimeError(
            f"wire fault: the simulated vMPL gave no JSON summary (exit status {sim.poll()})"
            + (f": {tail[-1]}" if tail else "")
        ) from None
    return summary


def run_wire_fault(
    config: RuntimeConfig,
    fault: str,
    *,
    rate_hz: float = 50.0,
    total_s: float = 2.5,
    fault_start_s: float = 0.6,
    fault_s: float = 1.0,
    flood_packets: int = 100_000,
    command: float = 0.2,
    workdir: str | os.PathLike[str] | None = None,
    startup_timeout_s: float = 30.0,
) -> WireFaultResult:
    """Run the chain for ``total_s`` with ``fault`` from ``fault_start_s`` for ``fault_s``.

    Times are session seconds, from the loop's first tick (the recording's ``t_s``). The
    peers are started first and the session begins once each has been heard from (a
    ``RuntimeError`` if not within ``startup_timeout_s``); what they sent before is discarded.
    The sender and the flooder are then told the session's start as a Unix time
    (``time.time()``) on their stdin and count their windows from it; the simulated vMPL counts
    its silence from the first datagram on its command port (``--silent-origin command``), the
    command the loop sends in its first tick. The vMPL's counts are read from its JSON summary
    (``--summary-json``) when it is stopped. Every child process is ended however this returns.
    A flood still sending at ``total_s`` (a loaded machine sends it slower than ``fault_s``)
    makes the session go on until it has ended and :data:`FLOOD_TAIL_S` more, so that each of
    its datagrams was either read by the loop or dropped by the kernel when the session ends.
    A script that calls this must do so under ``if __name__ == "__main__":``, as for any
    ``multiprocessing`` child: the vMPL's process imports the script's main module.

    Parameters
    ----------
    config : RuntimeConfig
        The session's configuration; the loop's rate is set to ``rate_hz``.
    fault : {"none", "decoder-silent", "hand-silent", "flood"}
    rate_hz, total_s, fault_start_s, fault_s : float
        The loop's rate, Hz; the session's length, the fault's start and length, s.
    flood_packets : int
        Datagrams sent by the flood.
    command : float
        The decoder's constant prediction.
    workdir : path, optional
        Where the recording (and the vMPL's config) go; a temporary directory otherwise.
    startup_timeout_s : float
        How long the peers may take to start, s.
    """
    if fault not in FAULTS:
        raise ValueError(f"fault: expected one of {FAULTS}, got {fault!r}")
    config = override(config, {"loop.rate_hz": rate_hz})
    g = build_synergy(config)
    tmp = tempfile.TemporaryDirectory() if workdir is None else None
    folder = Path(workdir if workdir is not None else tmp.name)  # type: ignore[union-attr]
    path = folder / f"fault-{fault}-{rate_hz:g}hz.csv"
    path.unlink(missing_ok=True)
    sim_config = folder / f"fault-{fault}-{rate_hz:g}hz-vmpl.toml"
    sim_config.write_text(to_toml(config))
    sim_port = _free_port()
    source = LibEmgSource(CommandMap.identity(g.n_controls), ("127.0.0.1", 0), hold_s=config.source.hold_s)
    link = VmplLink(("127.0.0.1", sim_port), ("127.0.0.1", 0), stale_s=config.link.stale_s)
    fault_end_s = fault_start_s + fault_s
    silent = ["--silent", f"{fault_start_s!r}:{fault_s!r}"] if fault == "hand-silent" else []
    quiet = (fault_start_s, fault_end_s) if fault == "decoder-silent" else (math.inf, math.inf)
    rt: Runtime | None = None
    try:
        with Peers() as peers:
            sim = peers.vmpl_sim(
                [
                    *("--quiet", "--summary-json", "--listen", f"127.0.0.1:{sim_port}"),
                    *("--send-to", f"127.0.0.1:{link.address[1]}", "--rate", repr(PEER_RATE_HZ)),
                    *("--object", "none", "--noise-sd", "0.05", "--seed", "1", "--config", str(sim_config)),
                    *silent,
                    *("--silent-origin", "command"),
                    *("--duration", repr(startup_timeout_s + total_s + LIFETIME_MARGIN_S)),
                ]
            )
            host, cmd_port, fb_port = "127.0.0.1", str(source.address[1]), str(link.address[1])
            text = str(np.array([command]))
            rate = repr(PEER_RATE_HZ)
            sender_args = [host, cmd_port, text, repr(quiet[0]), repr(quiet[1]), rate]
            sender = peers.script("the LibEMG-style sender", _SENDER, sender_args)
            told = [sender]
            if fault == "flood":
                flood_args = [host, cmd_port, fb_port, str(flood_packets), repr(fault_s), repr(fault_start_s)]
                told.append(peers.script("the flood", _FLOOD, flood_args, stdout=True))
            flood = told[1] if fault == "flood" else None
            heard: list[tuple[int, Peer, str]] = [
                (link.endpoint.fileno(), sim, "percept from the simulated vMPL"),
                (source.endpoint.fileno(), sender, "prediction from the LibEMG-style sender"),
            ]
            wait_heard(heard, startup_timeout_s)
            meta: dict[str, Any] = {"config": config.as_dict(), "fault": fault}
            rt = Runtime(
                build_controller(config, g),
                source,
                link,
                rate_hz=rate_hz,
                recorder=Recorder(path, meta, g.n_controls, g.n_joints),
            )
            for endpoint in (link.endpoint, source.endpoint):  # what came before the session
                while endpoint.drain():
                    pass
            wait_heard(heard, startup_timeout_s)  # the first tick reads fresh datagrams
            rss0 = rss_bytes()
            start = repr(time.time())
            for peer in told:
                peer.tell(start)
            timing = rt.run(until=_session_end(rt, total_s, flood))
            rss_growth = rss_bytes() - rss0
            summary = rt.summary()
            rt.shutdown(summary)
            sim_summary = _sim_summary(sim)
            flood_sent, flood_s = 0, 0.0
            if flood is not None:
                out = flood.wait(30.0)[0].split()
                flood_sent, flood_s = (int(out[0]), float(out[1])) if len(out) == 2 else (0, 0.0)
    finally:
        if rt is not None:
            rt.shutdown()
        source.close()
        link.close()
    rec = read_recording(path)
    if tmp is not None:
        tmp.cleanup()
    tick_t = rec.column("t_s")
    in_fault = np.asarray((tick_t >= fault_start_s) & (tick_t < fault_end_s), dtype=bool)
    after = np.flatnonzero((rec.column("watchdog") > 0) & (tick_t >= fault_start_s))
    fault_idx = np.flatnonzero(in_fault)
    return WireFaultResult(
        fault=fault,
        timing=timing,
        fault_ticks=(int(fault_idx[0]), int(fault_idx[-1])) if fault_idx.size else (-1, -1),
        watchdog_first_tick=int(after[0]) if after.size else -1,
        hold_ticks_in_fault=int(np.count_nonzero(rec.column("hold")[in_fault] > 0)),
        stale_feedback_ticks=int(np.count_nonzero(np.all(np.isnan(rec.block("fb")), axis=1))),
        source=summary["source"],
        link=summary["link"],
        sim_commands=sim_summary["commands"],
        sim_out_of_limits=int(sim_summary["out_of_limits"]),
        flood_sent=flood_sent,
        flood_s=flood_s,
        rss_growth=rss_growth,
        errors=dict(rt.errors),
        recording=rec,
    )
