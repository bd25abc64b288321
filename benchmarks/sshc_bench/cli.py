"""``sshc bench`` (through the ``sshc.commands`` entry point) and ``python -m sshc_bench``."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

__all__ = ["add_arguments", "add_parser", "main", "run"]

_DESCRIPTION = (
    "Time one step, as a user calls it, of the default SSHC controller (in motion and at rest), the "
    "paper's filter alone, the dense reference and filterpy's ExtendedKalmanFilter on the identical "
    "model, interleaved, with BLAS on one thread, after warm-up, at every size; and B controllers "
    "stepped together against looping the single controller. Needs the 'bench' extra."
)


def _size_list(text: str) -> list[str]:
    from sshc_bench.models import SIZES  # here, so that `sshc --help` does not load the benchmark

    names = [part.strip() for part in text.split(",") if part.strip()]
    unknown = [name for name in names if name not in SIZES]
    if not names or unknown:
        raise argparse.ArgumentTypeError(
            f"unknown size {', '.join(unknown) or repr(text)}; choose from {', '.join(SIZES)}"
        )
    return names


def _batch_list(text: str) -> list[int]:
    try:
        values = [int(part) for part in text.split(",") if part.strip()] if text.strip() else []
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected integers separated by commas, got {text!r}") from None
    if any(value < 1 for value in values):
        raise argparse.ArgumentTypeError(f"batch sizes must be >= 1, got {text!r}")
    return values


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The benchmark's options, on ``parser``."""
    parser.add_argument("--json", type=Path, metavar="FILE", help="also write the results as JSON")
    parser.add_argument("--quick", action="store_true", help="few steps and smaller batches (seconds)")
    parser.add_argument(
        "--breakdown", action="store_true", help="also time each default feature alone on the filter"
    )
    parser.add_argument(
        "--sizes",
        type=_size_list,
        metavar="NAMES",
        help="comma-separated sizes: paper, mpl, large, delay_dc3, delay_dc10, delay_dc25, delay_dc50, "
        "roc (all)",
    )
    parser.add_argument(
        "--batch-sizes",
        type=_batch_list,
        metavar="B,...",
        help="batch sizes, comma-separated ('' leaves the batches out; default 100,1000, quick 10,100)",
    )
    parser.set_defaults(func=run)


def add_parser(subparsers: Any) -> None:
    """Register ``sshc bench [--quick] [--breakdown] [--json FILE] [--sizes NAMES] [--batch-sizes B,...]``."""
    parser = subparsers.add_parser(
        "bench", help="time the SSHC step against the dense reference and filterpy", description=_DESCRIPTION
    )
    add_arguments(parser)


def run(args: argparse.Namespace) -> int:
    """Run the benchmark the arguments describe; print the tables; 2 on bad input or a missing extra."""
    try:
        import filterpy  # noqa: F401
        import threadpoolctl  # noqa: F401
    except ImportError as exc:
        print(
            f"sshc bench: {exc.name} is missing; install it with: pip install 'sshc[bench]'", file=sys.stderr
        )
        return 2
    target: Path | None = args.json
    if target is not None and (target.is_dir() or not target.parent.is_dir()):
        print(f"sshc bench: --json {target}: not a file in an existing folder", file=sys.stderr)
        return 2
    from sshc.cli.output import write_json_atomic
    from sshc_bench.report import format_table
    from sshc_bench.run import run_benchmark

    result = run_benchmark(
        quick=args.quick, sizes=args.sizes, batch_sizes=args.batch_sizes, breakdown=args.breakdown
    )
    print(format_table(result))
    if target is not None:
        write_json_atomic(target, result)
        print(f"wrote {target}")
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m sshc_bench [options]``: the same as ``sshc bench``."""
    parser = argparse.ArgumentParser(prog="python -m sshc_bench", description=_DESCRIPTION)
    add_arguments(parser)
    args = parser.parse_args(argv)
    return int(args.func(args))
