"""``sshc vmpl-sim``: the limb side of the vMPL protocol around the project's MPL hand.

With no arguments it behaves as Unity's vMPL does for the right arm: commands on
127.0.0.1:25000, percepts to 127.0.0.1:25001, 50 Hz. ``--physics`` runs the MuJoCo MPL-like hand
(needs ``mujoco``) instead of the kinematic one.
"""

from __future__ import annotations

import argparse
import signal
import sys
import threading
import time
from pathlib import Path
from typing import Any

__all__ = ["add_parser", "build_simulator"]


def add_parser(sub: Any) -> None:
    p = sub.add_parser(
        "vmpl-sim",
        help="a simulated vMPL (MiniVIE protocol) around the project's MPL hand",
        description="Receive vMPL joint commands, run the MPL hand (kinematic, or MuJoCo with --physics) "
        "with its object, and send percepts back.",
    )
    p.add_argument(
        "--listen", default="127.0.0.1:25000", metavar="HOST:PORT", help="commands (127.0.0.1:25000)"
    )
    p.add_argument(
        "--send-to", default="127.0.0.1:25001", metavar="HOST:PORT", help="percepts (127.0.0.1:25001)"
    )
    p.add_argument("--rate", type=float, default=50.0, metavar="HZ", help="step rate (50)")
    p.add_argument("--lockstep", action="store_true", help="step once per command instead of at --rate")
    p.add_argument("--physics", action="store_true", help="the MuJoCo MPL-like hand")
    p.add_argument("--object", choices=("grasp", "release", "none"), default="grasp", help="object (grasp)")
    p.add_argument("--config", type=Path, metavar="FILE", help="take [synergy] from this run config")
    p.add_argument("--noise-sd", type=float, default=0.05, metavar="RAD", help="feedback noise (0.05)")
    p.add_argument("--seed", type=int, default=0, metavar="S", help="noise seed (0)")
    p.add_argument("--duration", type=float, default=0.0, metavar="S", help="stop after S s (0: Ctrl-C)")
    p.add_argument("--quiet", action="store_true", help="no status line")
    p.set_defaults(func=_run)


def build_simulator(args: argparse.Namespace) -> Any:
    from sshc.runtime.config import build_synergy, default_config, load_config
    from sshc.runtime.plants import make_plant
    from sshc.runtime.udp import parse_address
    from sshc.runtime.vmpl_sim import VmplSimulator

    if not (args.rate > 0):
        raise ValueError(f"--rate: must be > 0, got {args.rate}")
    if not args.noise_sd >= 0:
        raise ValueError(f"--noise-sd: must be >= 0, got {args.noise_sd}")
    listen = parse_address(args.listen, "--listen")
    send_to = parse_address(args.send_to, "--send-to")
    config = load_config(args.config) if args.config is not None else default_config()
    g = build_synergy(config)
    plant, first = make_plant(
        g,
        physics=args.physics,
        obj=args.object,
        noise_sd=args.noise_sd,
        seed=args.seed,
        dt=1.0 / args.rate if args.physics else 0.02,
    )
    return VmplSimulator(
        plant, first, listen=listen, send_to=send_to, rate_hz=args.rate, lockstep=args.lockstep
    )


def _run(args: argparse.Namespace) -> int:
    try:
        sim = build_simulator(args)
    except (ValueError, OSError, ImportError) as exc:
        print(f"sshc vmpl-sim: {exc}", file=sys.stderr)
        return 2
    stop = threading.Event()
    previous = {s: signal.signal(s, lambda *_: stop.set()) for s in (signal.SIGINT, signal.SIGTERM)}
    print(
        f"vmpl-sim: commands on {sim.address[0]}:{sim.address[1]}, percepts to "
        f"{sim.endpoint.peer[0]}:{sim.endpoint.peer[1]}",
        file=sys.stderr,
    )
    worker = threading.Thread(target=sim.run, args=(stop, args.duration), daemon=True)
    worker.start()
    try:
        while worker.is_alive():
            worker.join(1.0)
            if not args.quiet:
                c = sim.counts
                print(
                    f"\rsteps {sim.steps} | commands {c.accepted} | dropped {c.n_dropped}"
                    f" | outside limits {sim.out_of_limits}",
                    end="",
                    file=sys.stderr,
                    flush=True,
                )
    finally:
        stop.set()
        worker.join(2.0)
        sim.close()
        for s, handler in previous.items():
            signal.signal(s, handler)
        time.sleep(0)
    print(file=sys.stderr)
    print(
        f"vmpl-sim: {sim.steps} steps; commands "
        + ", ".join(f"{k} {v}" for k, v in sim.counts.as_dict().items())
        + f"; outside limits {sim.out_of_limits}"
    )
    return 0
