"""Latency of the runtime loop: p50/p99/max and overruns at 50 Hz and 500 Hz, in process and over UDP.

Run from the repository root (it needs ../shared/data for the MPL synergy tables)::

    PYTHONPATH=src python benchmarks/runtime_latency.py [--ticks 10000] [--faults]

* in process: scripted source -> controller -> the kinematic MPL hand (no sockets);
* loopback UDP: LibEMG-style text from another process (at 50 Hz) -> controller -> vMPL
  datagrams to ``sshc vmpl-sim`` in another process (free-running at the loop's rate), percepts
  back;

either way the command closes the hand on the grasp's object and opens it again once every
:data:`CYCLE_S` seconds, whatever the rate;
* the controller's step beside the filter alone (:class:`sshc.SSHController` without safeguards);
* ``--faults``: the faults on the wire of :mod:`sshc.runtime.wire_faults` and what the loop did.

Latency is one tick's read-to-send time; jitter how late the tick woke; an overrun a tick that
ended after the next deadline. The load average is printed, as the figures depend on it.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
ROC = ROOT.parent / "shared" / "data" / "mpl_gen3_roc.xml"

_SENDER = r"""
import math, socket, sys, time
port, rate = int(sys.argv[1]), float(sys.argv[2])
s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
t0, k = time.perf_counter(), 0
while True:
    v = 0.3 * math.sin(2 * math.pi * k / rate / float(sys.argv[3]))
    s.sendto(("[%s] %r\n" % (repr(v), time.time())).encode(), ("127.0.0.1", port))
    k += 1
    time.sleep(max(0.0, t0 + k / rate - time.perf_counter()))
"""


def _config(**changes: object):
    from sshc.runtime.config import default_config, override

    return override(default_config(), {"synergy.file": str(ROC), "loop.status": False, **changes})


#: One close-open cycle of the scripted command, s: the hand closes on the object and opens again
#: in the same time at every rate.
CYCLE_S = 8.0


def _profile(ticks: int, rate: float) -> np.ndarray:
    t = np.arange(ticks) / rate
    return (0.3 * np.sin(2 * np.pi * t / CYCLE_S))[:, None]


def in_process(rate: float, ticks: int):
    from sshc.runtime.session import build_session
    from sshc.runtime.sources import ScriptedSource

    c = _config(**{"link.kind": "kinematic", "loop.rate_hz": rate})
    rt = build_session(c, source=ScriptedSource(_profile(ticks + 10, rate)))
    summary = rt.run(max_ticks=ticks)
    rt.shutdown()
    return summary, rt


def udp_session(changes: dict[str, object]):
    """A runtime over loopback UDP: a simulated vMPL and a LibEMG-style sender in child
    processes, and the session configured with ``changes``. Returns the runtime and the
    processes (terminate them when done)."""
    from sshc.runtime.session import build_session

    env = {**os.environ, "PYTHONPATH": str(ROOT / "src")}
    rate = changes.get("loop.rate_hz", 50.0)
    sim_port, fb_port, emg_port = _free_port(), _free_port(), _free_port()
    sim = subprocess.Popen(
        [
            sys.executable,
            "-c",
            "from sshc.cli.vmpl_sim import main; raise SystemExit(main())",
            "--quiet",
            "--listen",
            f"127.0.0.1:{sim_port}",
            "--send-to",
            f"127.0.0.1:{fb_port}",
            "--rate",
            str(rate),
            "--object",
            "grasp",
        ],
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    sender = subprocess.Popen([sys.executable, "-c", _SENDER, str(emg_port), "50", str(CYCLE_S)])
    try:
        c = _config(
            **{
                **changes,
                "source.kind": "libemg",
                "source.listen": f"127.0.0.1:{emg_port}",
                "source.hold_s": 0.1,
                "link.command_to": f"127.0.0.1:{sim_port}",
                "link.percepts_on": f"127.0.0.1:{fb_port}",
            }
        )
        rt = build_session(c)
    except BaseException:
        for p in (sender, sim):
            p.terminate()
            p.wait(10)
        raise
    time.sleep(3.0)  # let the simulator start
    return rt, [sender, sim]


def over_udp(rate: float, ticks: int):
    rt, procs = udp_session({"loop.rate_hz": rate})
    try:
        summary = rt.run(max_ticks=ticks)
        rt.shutdown()
    finally:
        for p in procs:
            p.terminate()
            p.wait(10)
    return summary, rt


def _free_port() -> int:
    import socket

    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def step_costs(n: int = 3000) -> list[tuple[str, np.ndarray]]:
    """Per-step time of the runtime's controller and of the filter alone, s (BLAS on one thread,
    as in the loop)."""
    from sshc.runtime.loop import one_blas_thread

    with one_blas_thread():
        return _step_costs(n)


def _step_costs(n: int) -> list[tuple[str, np.ndarray]]:
    from sshc import SSHController, default_params
    from sshc.runtime.config import build_controller, build_synergy
    from sshc.runtime.idle import IDLE_SETTLE_MIN
    from sshc.synergy.limited import JointLimitedSynergy

    c = _config()
    g = build_synergy(c)
    rng = np.random.default_rng(0)
    fb = g.joint_limits.clip(np.asarray(g(np.array([0.3])))) + rng.normal(0, 0.05, (n, 20))
    cmd = 0.2 * np.sin(np.arange(n) / 50.0)[:, None]
    out = []
    for name, ctl, between in (
        ("runtime controller (the default SSHController)", build_controller(c, g), False),
        ("  the same, deferred work settled between steps", build_controller(c, g), True),
        (
            "filter alone (SSHController, features=())",
            SSHController(default_params(JointLimitedSynergy(g), feedback_variance=0.05**2), features=()),
            False,
        ),
    ):
        ctl.reset()
        times, settles = np.empty(n), []
        for k in range(n):
            t0 = time.perf_counter()
            ctl.step(fb[k], cmd[k])
            times[k] = time.perf_counter() - t0
            if between and ctl.deferred_work() >= IDLE_SETTLE_MIN:  # as the loop does in idle time
                t1 = time.perf_counter()
                ctl.settle()
                settles.append(time.perf_counter() - t1)
        out.append((name, times))
        if between:
            out.append((f"  the settles themselves ({len(settles)})", np.array(settles)))
    return out


#: Where the fault sessions' fault starts, s (run_wire_fault's default).
FAULT_START_S = 0.6


def faults(rates: list[float]) -> None:
    from sshc.runtime.wire_faults import FAULTS, run_wire_fault

    print(
        "\nFaults on the wire (loopback UDP, the sender and the vMPL in processes of their own;"
        " fault from 0.6 s for 1.0 s of a 2.5 s session)"
    )
    header = (
        f"{'fault':15s} {'rate':>6s} {'load':>5s} {'ticks':>5s} {'Hz':>6s} {'p99 ms':>7s} {'max ms':>7s}"
        f" {'overr':>5s}"
        f" {'wd tick/s':>11s} {'hold':>4s} {'stale fb':>8s} {'cmd drop':>8s} {'fb drop':>7s}"
        f" {'superseded':>10s} {'sent bad':>8s} {'rss kB':>6s}"
    )
    print(header)
    for rate in rates:
        for fault in FAULTS:
            load = os.getloadavg()[0]
            with tempfile.TemporaryDirectory() as tmp:
                r = run_wire_fault(_config(), fault, rate_hz=rate, workdir=tmp, fault_start_s=FAULT_START_S)
            t = r.timing
            bad = r.sim_commands["dropped"] + r.sim_out_of_limits
            wd = "-"
            if r.watchdog_first_tick >= 0:  # in ticks, and in the recording's seconds
                wd_s = r.recording.column("t_s")[r.watchdog_first_tick] - FAULT_START_S
                wd = f"{r.watchdog_first_tick - r.fault_ticks[0]:+d}/{wd_s:.2f}s"
            print(
                f"{fault:15s} {rate:6.0f} {load:5.2f} {t.ticks:5d} {t.rate_hz:6.1f}"
                f" {t.latency_p99 * 1e3:7.3f} {t.latency_max * 1e3:7.3f} {t.overruns:5d} {wd:>11s}"
                f" {r.hold_ticks_in_fault:4d}"
                f" {r.stale_feedback_ticks:8d} {r.source['dropped']:8d} {r.link['dropped']:7d}"
                f" {r.source['superseded'] + r.link['superseded']:10d} {bad:8d} {r.rss_growth // 1024:6d}"
            )
            if fault == "flood":
                print(
                    f"{'':15s} flood: {r.flood_sent} packets sent in {r.flood_s:.2f} s;"
                    " drops by reason: source "
                    + str({k: v for k, v in r.source.items() if k.startswith("dropped_")})
                    + ", link "
                    + str({k: v for k, v in r.link.items() if k.startswith("dropped_")})
                )
    print(
        "wd tick/s: ticks (and seconds) from the fault's start to the watchdog acting;"
        " hold: ticks held in the fault;"
        " stale fb: ticks without fresh feedback; sent bad: non-finite or out-of-limit commands the vMPL got;"
        " load: the 1-minute load average at the session's start"
    )


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--ticks", type=int, default=10_000, help="ticks per configuration (10000)")
    parser.add_argument("--rates", type=float, nargs="+", default=[50.0, 500.0])
    parser.add_argument("--faults", action="store_true", help="also the faults on the wire")
    parser.add_argument("--skip-latency", action="store_true")
    args = parser.parse_args(argv)
    print(
        f"load average at start: {' '.join(f'{x:.2f}' for x in os.getloadavg())}; {os.cpu_count()} cores;"
        f" python {sys.version.split()[0]}"
    )
    if not args.skip_latency:
        print(f"\nLoop latency, {args.ticks} ticks each (controller dt = one period)")
        print(
            f"{'path':10s} {'rate':>6s} {'ticks':>6s} {'Hz':>7s} {'lat p50':>8s} {'p99':>7s} {'max':>7s}"
            f" {'jit p99':>8s} {'max':>7s} {'overruns':>8s} {'missed':>6s}  ms"
        )
        for rate in args.rates:
            for name, fn in (("in-process", in_process), ("udp", over_udp)):
                s, rt = fn(rate, args.ticks)
                print(
                    f"{name:10s} {rate:6.0f} {s.ticks:6d} {s.rate_hz:7.2f} {s.latency_p50 * 1e3:8.3f}"
                    f" {s.latency_p99 * 1e3:7.3f} {s.latency_max * 1e3:7.3f} {s.jitter_p99 * 1e3:8.3f}"
                    f" {s.jitter_max * 1e3:7.3f} {s.overruns:8d} {s.missed:6d}"
                )
                if rt.settler is not None:
                    print(f"{'':10s} idle settles {rt.settler.summary()}")
                if name == "udp":
                    print(f"{'':10s} source {rt.source.counts.as_dict()}")
                    print(f"{'':10s} link {rt.link.counts.as_dict()}")
        print("\nController step (3000 steps, 1 control dimension, 20 joints)")
        for name, times in step_costs():
            p = np.percentile(times, [50, 99]) * 1e3
            print(f"  {name:48s} p50 {p[0]:.3f} ms  p99 {p[1]:.3f} ms  max {times.max() * 1e3:.3f} ms")
    if args.faults:
        faults(args.rates)
    print(f"\nload average at end: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
