"""The progress callback the long-running functions accept (drawn by :mod:`sshc.cli.progress`)."""

from __future__ import annotations

from collections.abc import Callable

__all__ = ["ProgressFn", "ticker"]

#: ``progress(done, total, label)``: ``done`` of ``total`` units finished, the last one ``label``.
ProgressFn = Callable[[int, int, str], None]


def ticker(progress: ProgressFn | None, total: int) -> Callable[[str], None]:
    """``tick(label)``: count one finished unit of ``total`` and report it to ``progress`` (a no-op
    when ``progress`` is ``None``)."""
    done = 0

    def tick(label: str) -> None:
        nonlocal done
        done += 1
        if progress is not None:
            progress(done, max(total, done), label)

    return tick
