"""Benchmarks of the ``sshc`` package: one controller step as a user calls it, and batches.

The package imports the core (``sshc``) and is never imported by it. ``sshc bench`` (registered
through the ``sshc.commands`` entry point) and ``python -m sshc_bench`` run it.

Modules: :mod:`~sshc_bench.models` (sizes, parameters, inputs, the controllers),
:mod:`~sshc_bench.timing` (the measurement), :mod:`~sshc_bench.reference` (filterpy on the same
model, and the agreement check), :mod:`~sshc_bench.single` and :mod:`~sshc_bench.batched` (what is
timed), :mod:`~sshc_bench.run` (all of it), :mod:`~sshc_bench.report` (the tables) and
:mod:`~sshc_bench.cli`.
"""

from typing import Any

__all__ = ["format_table", "run_benchmark"]


def __getattr__(name: str) -> Any:
    """``run_benchmark`` and ``format_table``, imported on first use (``sshc --help`` stays fast)."""
    if name == "run_benchmark":
        from sshc_bench.run import run_benchmark

        return run_benchmark
    if name == "format_table":
        from sshc_bench.report import format_table

        return format_table
    raise AttributeError(f"module 'sshc_bench' has no attribute {name!r}")
