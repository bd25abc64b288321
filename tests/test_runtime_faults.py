"""Faults on the wire (loopback UDP): a silent decoder, a silent hand, a flood of 10^5 packets.

The decoder and the hand run in processes of their own. No timing is asserted: what the loop did
is read from its recording and counters, what the hand got from its JSON summary (the benchmark,
benchmarks/runtime_latency.py --faults, prints the rates and latencies).
"""

from __future__ import annotations

import math
import multiprocessing
import os
from pathlib import Path

import numpy as np
import pytest

from runtime_helpers import config
from sshc.runtime.wire_faults import run_wire_fault

CFG = config()
DT = 0.02
#: Ticks from the decoder's last packet until the watchdog must act: the source's hold, the
#: controller's watchdog, and two ticks for the 50 Hz sender's phase and rounding.
WATCHDOG_TICKS = math.ceil((CFG.source.hold_s + CFG.controller.watchdog_s) / DT) + 2


def _sent_is_safe(result) -> None:
    out = result.recording.block("out")
    assert np.all(np.isfinite(out))
    assert result.sim_out_of_limits == 0 and result.sim_commands["dropped"] == 0
    assert result.sim_commands["accepted"] > 0  # the vMPL's own counts, from its summary
    assert not result.errors
    for counts in (result.source, result.link):
        assert counts["received"] == counts["accepted"] + counts["superseded"] + counts["dropped"]
        assert counts.get("kernel_dropped", 0) >= 0


def test_a_silent_decoder_trips_the_watchdog_and_the_hand_holds(tmp_path) -> None:
    r = run_wire_fault(CFG, "decoder-silent", workdir=tmp_path)
    _sent_is_safe(r)
    start, end = r.fault_ticks
    assert start < r.watchdog_first_tick <= start + WATCHDOG_TICKS
    rec = r.recording
    holding = np.flatnonzero(rec.column("hold") > 0)
    assert holding.size > 0.6 * (end - start)
    # while held, nothing moves the hand: the command stays where it was
    out = rec.block("out")[holding]
    assert np.abs(np.diff(out, axis=0)).max() < 1e-9
    # the decoder comes back: the watchdog lets go and the hand follows the command again
    assert rec.column("watchdog")[-1] == 0 and rec.column("hold")[-1] == 0
    assert r.source["stale_ticks"] >= 0.8 * (end - start)


def test_a_silent_hand_is_missing_feedback_not_a_stop(tmp_path) -> None:
    r = run_wire_fault(CFG, "hand-silent", workdir=tmp_path)
    _sent_is_safe(r)
    start, end = r.fault_ticks
    fb = r.recording.block("fb")
    missing = np.flatnonzero(np.all(np.isnan(fb), axis=1))
    stale_ticks = math.ceil(CFG.link.stale_s / DT)
    assert missing.size >= (end - start) - stale_ticks - 3
    assert missing.min() >= start and missing.max() <= end + 3
    assert np.all(np.isfinite(fb[-5:]))  # the percepts came back
    # the decoder never stopped, so the watchdog never acted
    assert r.watchdog_first_tick == -1
    # the hand kept closing on the command through the gap
    pos = r.recording.block("pos")[:, 0]
    assert pos[end] > pos[start]


def test_a_flood_is_counted_dropped_and_neither_stalls_nor_grows(tmp_path) -> None:
    r = run_wire_fault(CFG, "flood", workdir=tmp_path, flood_packets=100_000)
    _sent_is_safe(r)
    assert r.flood_sent == 100_000
    if "kernel_dropped" in r.source:  # what the kernel dropped (full buffer) plus what the loop read
        seen = sum(r.source[k] + r.link[k] for k in ("received", "kernel_dropped"))
        assert seen >= 100_000
    assert r.source["dropped"] > 0 and r.link["dropped"] > 0
    assert r.recording.data.shape[0] >= 100  # the loop kept ticking through it
    assert r.rss_growth < 8 * 2**20


def _running_peers() -> list[str]:
    """Command lines of this process's children that still run (multiprocessing's fork server
    and resource tracker aside)."""
    found = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
            cmdline = (stat.parent / "cmdline").read_bytes().replace(b"\0", b" ").decode()
        except (OSError, IndexError):
            continue
        if int(fields[1]) == os.getpid() and fields[0] != "Z" and "from multiprocessing." not in cmdline:
            found.append(cmdline)
    return found


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="needs /proc")
def test_peers_that_are_not_heard_in_time_are_a_clear_error_and_all_ended(tmp_path) -> None:
    with pytest.raises(RuntimeError, match=r"^no .* within 0\.001 s$"):
        run_wire_fault(CFG, "flood", workdir=tmp_path, startup_timeout_s=1e-3)
    assert not multiprocessing.active_children()
    assert _running_peers() == []


@pytest.mark.parametrize("fault", ["nonsense"])
def test_unknown_fault_is_refused(fault: str) -> None:
    with pytest.raises(ValueError, match="fault"):
        run_wire_fault(CFG, fault)
