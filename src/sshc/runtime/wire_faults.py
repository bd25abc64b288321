"""Faults on the wire: the whole chain over loopback UDP with one fault injected.

The chain is a LibEMG-style sender (a thread sending ``str(array) + " " + time`` at 50 Hz), the
runtime (:class:`~sshc.runtime.libemg.LibEmgSource` -> the controller ->
:class:`~sshc.runtime.links.VmplLink`) and the simulated vMPL (free-running at 50 Hz). Faults:

* ``decoder-silent``: the sender stops for ``fault_s``;
* ``hand-silent``: the vMPL stops sending percepts for ``fault_s`` (it still moves);
* ``flood``: another process sends ``flood_packets`` datagrams within ``fault_s`` (bad text, NaN
  and huge predictions to the command port; wrong sizes, NaN and huge angles to the percept
  port);
* ``none``: nothing.

:func:`run_wire_fault` returns what the loop did; the session is recorded for inspection.
"""

from __future__ import annotations

import math
import os
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from sshc.runtime.config import RuntimeConfig, build_controller, build_synergy, override
from sshc.runtime.libemg import LibEmgSource
from sshc.runtime.links import VmplLink
from sshc.runtime.loop import Runtime
from sshc.runtime.mapping import CommandMap
from sshc.runtime.plants import make_plant
from sshc.runtime.recording import Recorder, Recording, read_recording
from sshc.runtime.timing import TimingSummary
from sshc.runtime.vmpl_sim import VmplSimulator

__all__ = ["FAULTS", "WireFaultResult", "rss_bytes", "run_wire_fault"]

FAULTS = ("none", "decoder-silent", "hand-silent", "flood")

_FLOOD = r"""
import socket, struct, sys, time
host = sys.argv[1]
cmd_port, fb_port, n, seconds = int(sys.argv[2]), int(sys.argv[3]), int(sys.argv[4]), float(sys.argv[5])
s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
bad = [b"[ 0.1 0.2 ", b"\xff\xfe", b"[ nan ] 1.0\n", b"[ 1e308 ] 1.0\n", b"hello", b"[ 0.2 ] inf\n",
       struct.pack("<81f", *([float("nan")] * 81)), struct.pack("<81f", *([3e38] * 81)),
       b"\x00" * 323, b"\x01" * 700]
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


def _sender(
    address: tuple[str, int], stop: threading.Event, quiet: tuple[float, float], value: float
) -> None:
    import socket

    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        t0 = time.perf_counter()
        k = 0
        while not stop.is_set():
            t = time.perf_counter() - t0
            if not quiet[0] <= t < quiet[1]:
                s.sendto((str(np.array([value])) + " " + str(time.time()) + "\n").encode(), address)
            k += 1
            stop.wait(max(0.0, t0 + k * 0.02 - time.perf_counter()))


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
) -> WireFaultResult:
    """Run the chain for ``total_s`` with ``fault`` from ``fault_start_s`` for ``fault_s``."""
    if fault not in FAULTS:
        raise ValueError(f"fault: expected one of {FAULTS}, got {fault!r}")
    config = override(config, {"loop.rate_hz": rate_hz})
    g = build_synergy(config)
    plant, first = make_plant(g, physics=False, obj="none", noise_sd=0.05, seed=1, dt=0.02)
    source = LibEmgSource(CommandMap.identity(g.n_controls), ("127.0.0.1", 0), hold_s=config.source.hold_s)
    link = VmplLink(("127.0.0.1", 1), ("127.0.0.1", 0), stale_s=config.link.stale_s)
    sim = VmplSimulator(plant, first, listen=("127.0.0.1", 0), send_to=link.address, rate_hz=50.0)
    link.endpoint.peer = sim.address
    tmp = tempfile.TemporaryDirectory() if workdir is None else None
    path = Path(workdir if workdir is not None else tmp.name) / f"fault-{fault}-{rate_hz:g}hz.csv"  # type: ignore[union-attr]
    path.unlink(missing_ok=True)
    meta: dict[str, Any] = {"config": config.as_dict(), "fault": fault}
    rt = Runtime(
        build_controller(config, g),
        source,
        link,
        rate_hz=rate_hz,
        recorder=Recorder(path, meta, g.n_controls, g.n_joints),
    )
    stop = threading.Event()
    quiet = (fault_start_s, fault_start_s + fault_s) if fault == "decoder-silent" else (math.inf, math.inf)
    threads = [
        threading.Thread(target=sim.run, args=(stop,), daemon=True),
        threading.Thread(target=_sender, args=(source.address, stop, quiet, command), daemon=True),
    ]
    for t in threads:
        t.start()
    flood: subprocess.Popen[str] | None = None
    switch = sys.getswitchinterval()
    sys.setswitchinterval(0.0005)  # the sender and the vMPL share this process: hand the GIL on quickly
    rss0 = rss_bytes()
    t0 = time.perf_counter()

    def injector() -> bool:
        nonlocal flood
        t = time.perf_counter() - t0
        if fault == "hand-silent":
            (sim.silent.set if fault_start_s <= t < fault_start_s + fault_s else sim.silent.clear)()
        if fault == "flood" and flood is None and t >= fault_start_s:
            flood = subprocess.Popen(
                [
                    sys.executable,
                    "-c",
                    _FLOOD,
                    "127.0.0.1",
                    str(source.address[1]),
                    str(link.address[1]),
                    str(flood_packets),
                    str(fault_s),
                ],
                stdout=subprocess.PIPE,
                text=True,
            )
        return False

    try:
        timing = rt.run(duration_s=total_s, until=injector)
        rss_growth = rss_bytes() - rss0
    finally:
        sys.setswitchinterval(switch)
        stop.set()
        sent = 0
        if flood is not None:
            out, _ = flood.communicate(timeout=30)
            sent = int(out.split()[0]) if out.strip() else 0
        summary = rt.summary()
        rt.shutdown(summary)
        for t in threads:
            t.join(2.0)
        sim.close()
    rec = read_recording(path)
    if tmp is not None:
        tmp.cleanup()
    tick_t = rec.column("t_s")
    in_fault = np.asarray((tick_t >= fault_start_s) & (tick_t < fault_start_s + fault_s), dtype=bool)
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
        sim_commands=sim.counts.as_dict(),
        sim_out_of_limits=sim.out_of_limits,
        flood_sent=sent,
        rss_growth=rss_growth,
        errors=dict(rt.errors),
        recording=rec,
    )
