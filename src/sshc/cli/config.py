"""``sshc config``: write the default controller configuration, or check one (``--config FILE``)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

__all__ = ["add_parser"]


def _run(args: argparse.Namespace) -> int:
    from sshc.config import ControllerConfig, read_controller_config, write_controller_config

    if args.write is not None:
        target: Path = args.write
        if target.exists() and not args.force:
            print(f"sshc config: {target} exists (--force to replace it)", file=sys.stderr)
            return 2
        if not target.parent.is_dir():
            print(f"sshc config: {target.parent} is not a folder", file=sys.stderr)
            return 2
        write_controller_config(ControllerConfig(), target)
        print(f"wrote {target}")
        return 0
    config = read_controller_config(args.check)
    names = [f.name for f in config.features()]
    print(f"{args.check}: valid; features {', '.join(names) if names else 'none (the filter alone)'}")
    print(f"filter: {config.filter}")
    return 0


def add_parser(subparsers: Any) -> None:
    """Register ``sshc config (--write FILE | --check FILE)``."""
    parser = subparsers.add_parser(
        "config",
        help="write the default controller configuration (TOML) or check one",
        description="A controller configuration holds the SSHC's tuning and its features; every "
        "command that runs an SSHC reads one with --config FILE. Takes well under a second.",
    )
    group = parser.add_mutually_exclusive_group(required=True)
    group.add_argument("--write", type=Path, metavar="FILE", help="write the defaults to FILE")
    group.add_argument("--check", type=Path, metavar="FILE", help="read FILE and say what it sets")
    parser.add_argument("--force", action="store_true", help="replace an existing FILE")
    parser.set_defaults(func=_run)
