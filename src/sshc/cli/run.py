"""``sshc run``: the SSHC between a command source and a hand, at a fixed rate.

Reads ``--config FILE`` (TOML, see docs/runtime.md), applies the flags on top, runs until the
duration has passed, the scripted profile has ended (scripted source only) or Ctrl-C / SIGTERM,
then sends the last safe posture and prints the summary. ``--write-config FILE`` writes the
defaults (with the flags applied) and exits.
"""

from __future__ import annotations

import argparse
import signal
import sys
import threading
import tomllib
from pathlib import Path
from typing import Any

__all__ = ["add_parser", "parse_assignment"]


def parse_assignment(text: str) -> tuple[str, Any]:
    """``SECTION.KEY=VALUE`` with VALUE read as TOML (a bare word is a string)."""
    key, sep, raw = text.partition("=")
    if not sep or "." not in key:
        raise argparse.ArgumentTypeError(f"expected SECTION.KEY=VALUE, got {text!r}")
    try:
        value = tomllib.loads(f"v = {raw}")["v"]
    except tomllib.TOMLDecodeError:
        value = raw
    return key.strip(), value


def add_parser(sub: Any) -> None:
    p = sub.add_parser(
        "run",
        help="run the SSHC between a decoder and a hand in real time",
        description="Run the SSHC at a fixed rate between a command source (scripted, keyboard, LibEMG, "
        "LSL) and a hand link (vMPL over UDP, or an in-process kinematic/MuJoCo hand).",
    )
    p.add_argument("--config", type=Path, metavar="FILE", help="TOML configuration (defaults if omitted)")
    p.add_argument("--write-config", type=Path, metavar="FILE", help="write the configuration and exit")
    p.add_argument("--link", choices=("vmpl", "kinematic", "mujoco"), help="hand link (link.kind)")
    p.add_argument("--source", choices=("scripted", "libemg", "lsl", "keyboard"), help="source.kind")
    p.add_argument("--rate", type=float, metavar="HZ", help="loop rate (loop.rate_hz)")
    p.add_argument("--duration", type=float, metavar="S", help="stop after S seconds (loop.duration_s)")
    p.add_argument("--record", metavar="PATH", help="recording file (recording.path; {time} allowed)")
    p.add_argument(
        "--set",
        type=parse_assignment,
        action="append",
        default=[],
        metavar="SECTION.KEY=VALUE",
        help="override any configuration key (repeatable)",
    )
    p.add_argument("--quiet", action="store_true", help="no live status line")
    p.set_defaults(func=_run)


def _config(args: argparse.Namespace) -> Any:
    from sshc.runtime.config import default_config, load_config, override

    config = load_config(args.config) if args.config is not None else default_config()
    flags = {
        "link.kind": args.link,
        "source.kind": args.source,
        "loop.rate_hz": args.rate,
        "loop.duration_s": args.duration,
        "recording.path": args.record,
    }
    changes = {k: v for k, v in flags.items() if v is not None} | dict(args.set)
    if args.quiet:
        changes["loop.status"] = False
    return override(config, changes) if changes else config


def _run(args: argparse.Namespace) -> int:
    from sshc.runtime.config import to_toml
    from sshc.runtime.loop import format_summary
    from sshc.runtime.session import build_session
    from sshc.runtime.sources import ScriptedSource

    try:
        config = _config(args)
        if args.write_config is not None:
            if args.write_config.exists():
                raise ValueError(f"--write-config: {args.write_config} exists")
            args.write_config.write_text(to_toml(config), encoding="utf-8")
            print(f"wrote {args.write_config}")
            return 0
        runtime = build_session(config)
    except (ValueError, OSError) as exc:
        print(f"sshc run: {exc}", file=sys.stderr)
        return 2
    stop = threading.Event()
    reason = {"why": "finished"}

    def on_signal(signum: int, _frame: Any) -> None:
        reason["why"] = signal.Signals(signum).name
        stop.set()

    previous = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    source = runtime.source
    scripted = isinstance(source, ScriptedSource) and config.loop.duration_s == 0
    try:
        runtime.run(
            duration_s=config.loop.duration_s,
            stop=stop,
            until=(lambda: source.done) if isinstance(source, ScriptedSource) and scripted else None,
            status=(lambda line: print("\r" + line, end="", file=sys.stderr, flush=True))
            if config.loop.status
            else None,
            status_interval_s=config.loop.status_interval_s,
        )
    finally:
        summary = runtime.summary()
        runtime.shutdown(summary)
        for s, handler in previous.items():
            signal.signal(s, handler)
    if config.loop.status:
        print(file=sys.stderr)
    print(f"stopped: {reason['why']}; last safe posture sent, velocity zero")
    print(format_summary(summary))
    if runtime.recorder is not None:
        print(f"recorded {runtime.recorder.rows} ticks to {runtime.recorder.path}")
    return 0
