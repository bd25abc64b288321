"""Progress of long runs on stderr (``tqdm``): one bar per stage, with the time left.

The runners (:func:`sshc.scenarios.reproduce.run_scenarios` and others) take an optional
``progress`` callback of type :data:`ProgressFn`, called as ``progress(done, total, label)``
after each finished unit of work (a controller's scenarios, a trial, a frontier point); by
default they report nothing. :func:`progress_bar` gives such a callback that draws a bar, or
does nothing when stderr is not a terminal or ``quiet`` is set.
"""

from __future__ import annotations

import sys
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

from sshc._progress import ProgressFn

__all__ = ["ProgressFn", "add_quiet_argument", "no_progress", "progress_bar"]


def no_progress(done: int, total: int, label: str) -> None:
    """The default callback: reports nothing."""


def add_quiet_argument(parser: Any) -> None:
    """Add ``--quiet`` (no progress display) to a subcommand's parser."""
    parser.add_argument(
        "--quiet", action="store_true", help="no progress display (also off when stderr is not a terminal)"
    )


@contextmanager
def progress_bar(stage: str, quiet: bool = False) -> Iterator[ProgressFn]:
    """A :data:`ProgressFn` drawing a ``tqdm`` bar named ``stage`` on stderr, closed on exit.

    Quiet (a no-op) when ``quiet`` is true or stderr is not a terminal.
    """
    if quiet or not sys.stderr.isatty():
        yield no_progress
        return
    from tqdm import tqdm

    bar: Any = None

    def update(done: int, total: int, label: str) -> None:
        nonlocal bar
        if bar is None:
            bar = tqdm(total=total, desc=stage, unit="step", file=sys.stderr, leave=False, dynamic_ncols=True)
        bar.total = total
        bar.set_postfix_str(label, refresh=False)
        bar.update(done - bar.n)

    try:
        yield update
    finally:
        if bar is not None:
            bar.close()
