"""``sshc bench``: time one SSHC step against the dense reference and filterpy."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

__all__ = ["add_parser"]


def add_parser(subparsers: Any) -> None:
    """Register ``sshc bench [--json FILE] [--quick]``."""
    parser = subparsers.add_parser(
        "bench",
        help="time the SSHC step against the dense reference and filterpy (needs the 'bench' extra)",
        description="Time one step of this project's structure-aware SSHC, its dense reference and "
        "filterpy's ExtendedKalmanFilter on the identical model, interleaved, with BLAS on one "
        "thread, after warm-up; and batched controllers against looping the single step. With the "
        "'fast' extra (numba) installed, the optional compiled step is timed as another column.",
    )
    parser.add_argument("--json", type=Path, metavar="FILE", help="also write the results as JSON")
    parser.add_argument("--quick", action="store_true", help="fewer repetitions (about 20 s)")
    parser.set_defaults(func=_run)


def _run(args: argparse.Namespace) -> int:
    try:
        import filterpy  # noqa: F401
        import threadpoolctl  # noqa: F401
    except ImportError as exc:
        print(f"sshc bench: {exc.name} is missing; install it with: pip install 'sshc[bench]'")
        return 2
    from sshc.bench import format_table, run_benchmark
    from sshc.cli.output import write_json_atomic

    result = run_benchmark(quick=args.quick)
    print(format_table(result))
    if args.json is not None:
        write_json_atomic(args.json, result)
        print(f"wrote {args.json}")
    return 0
