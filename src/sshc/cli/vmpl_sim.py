"""``sshc vmpl-sim``: the limb side of the vMPL protocol around the project's MPL hand.

With no arguments it behaves as Unity's vMPL does for the right arm: commands on
127.0.0.1:25000, percepts to 127.0.0.1:25001, 50 Hz. ``--physics`` runs the MuJoCo MPL-like hand
(needs ``mujoco``) instead of the kinematic one. ``--silent START:DURATION`` withholds the
percepts for a while (a hand that goes quiet); ``--summary-json`` ends with one JSON line on
stdout saying what it received and sent.
"""

from __future__ import annotations

import argparse
import json
import math
import signal
import sys
import threading
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

__all__ = ["add_parser", "build_simulator", "main", "parse_origin", "parse_silences", "summary_json"]

_DESCRIPTION = (
    "Receive vMPL joint commands, run the MPL hand (kinematic, or MuJoCo with --physics) "
    "with its object, and send percepts back."
)


def add_parser(sub: Any) -> None:
    p = sub.add_parser(
        "vmpl-sim",
        help="a simulated vMPL (MiniVIE protocol) around the project's MPL hand",
        description=_DESCRIPTION,
    )
    _add_arguments(p)


def _add_arguments(p: argparse.ArgumentParser) -> None:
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
    p.add_argument(
        "--silent",
        action="append",
        default=[],
        metavar="START:DURATION",
        help="send no percepts for DURATION s from START s after the origin (repeatable)",
    )
    p.add_argument(
        "--silent-origin",
        default="step",
        metavar="ORIGIN",
        help="where --silent counts from: 'step' (the first step), 'command' (the first datagram "
        "on the command port) or a Unix time in s (step)",
    )
    p.add_argument(
        "--summary-json",
        action="store_true",
        help="on exit print one JSON line on stdout: steps, command counts, commands outside the "
        "limits, percepts sent and withheld",
    )
    p.add_argument("--quiet", action="store_true", help="no status line")
    p.set_defaults(func=_run)


def _seconds(part: str, what: str, where: str, text: str) -> float:
    try:
        value = float(part)
    except ValueError:
        raise ValueError(f"{where}: {what} {part!r} is not a number of seconds, in {text!r}") from None
    if not math.isfinite(value):
        raise ValueError(f"{where}: {what} must be finite, got {text!r}")
    return value


def parse_silences(texts: Sequence[str], where: str = "--silent") -> tuple[tuple[float, float], ...]:
    """``["START:DURATION", ...]`` as windows ``((start, end), ...)``, s, in the order given.

    START >= 0 and DURATION > 0; a ``ValueError`` names ``where`` and the bad value.
    """
    windows = []
    for text in texts:
        start_text, sep, duration_text = str(text).partition(":")
        if not sep:
            raise ValueError(f"{where}: expected START:DURATION in seconds, got {text!r}")
        start = _seconds(start_text, "START", where, text)
        duration = _seconds(duration_text, "DURATION", where, text)
        if start < 0:
            raise ValueError(f"{where}: START must be >= 0, got {text!r}")
        if duration <= 0:
            raise ValueError(f"{where}: DURATION must be > 0, got {text!r}")
        windows.append((start, start + duration))
    return tuple(windows)


def parse_origin(text: str, where: str = "--silent-origin") -> str | float:
    """``"step"``, ``"command"`` or a Unix time (s, > 0) as a float; ``ValueError`` otherwise."""
    from sshc.runtime.vmpl_sim import ORIGINS

    if text in ORIGINS:
        return text
    try:
        value = float(text)
    except ValueError:
        raise ValueError(f"{where}: expected 'step', 'command' or a Unix time in s, got {text!r}") from None
    if not (math.isfinite(value) and value > 0):
        raise ValueError(f"{where}: a Unix time must be finite and > 0, got {text!r}")
    return value


def build_simulator(args: argparse.Namespace) -> Any:
    from sshc.runtime.config import build_synergy, default_config, load_config
    from sshc.runtime.plants import make_plant
    from sshc.runtime.udp import parse_address
    from sshc.runtime.vmpl_sim import VmplSimulator

    if not (args.rate > 0):
        raise ValueError(f"--rate: must be > 0, got {args.rate}")
    if not args.noise_sd >= 0:
        raise ValueError(f"--noise-sd: must be >= 0, got {args.noise_sd}")
    if not (math.isfinite(args.duration) and args.duration >= 0):
        raise ValueError(f"--duration: must be >= 0 and finite, got {args.duration}")
    silences = parse_silences(getattr(args, "silent", []))
    origin = parse_origin(getattr(args, "silent_origin", "step"))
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
        plant,
        first,
        listen=listen,
        send_to=send_to,
        rate_hz=args.rate,
        lockstep=args.lockstep,
        silences=silences,
        origin=origin,
    )


def summary_json(sim: Any) -> str:
    """The simulator's :meth:`~sshc.runtime.vmpl_sim.VmplSimulator.summary` as one JSON line."""
    return json.dumps(sim.summary(), sort_keys=True)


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
    if getattr(args, "summary_json", False):
        print(summary_json(sim), flush=True)
        return 0
    print(
        f"vmpl-sim: {sim.steps} steps; commands "
        + ", ".join(f"{k} {v}" for k, v in sim.counts.as_dict().items())
        + f"; outside limits {sim.out_of_limits}; percepts sent {sim.percepts_sent}"
    )
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """``sshc vmpl-sim`` on its own (``from sshc.cli.vmpl_sim import main; raise SystemExit(main())``),
    without loading the other subcommands: what a harness starting it as a child process uses."""
    parser = argparse.ArgumentParser(prog="sshc vmpl-sim", description=_DESCRIPTION)
    _add_arguments(parser)
    args = parser.parse_args(argv)
    return int(args.func(args))
