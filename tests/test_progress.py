"""The progress display: a tqdm bar on a terminal, silence otherwise; the runners' callback."""

from __future__ import annotations

import io

import pytest

from sshc.cli.progress import no_progress, progress_bar
from sshc.scenarios.reproduce import ReproduceConfig, run_frontier


class _Terminal(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_bar_on_a_terminal_and_quiet_otherwise(monkeypatch: pytest.MonkeyPatch) -> None:
    term = _Terminal()
    monkeypatch.setattr("sys.stderr", term)
    with progress_bar("stage") as progress:
        for i in range(1, 4):
            progress(i, 3, f"unit {i}")
    assert "stage" in term.getvalue() and "/3 [" in term.getvalue()
    with progress_bar("stage", quiet=True) as progress:
        assert progress is no_progress
    monkeypatch.setattr("sys.stderr", io.StringIO())
    with progress_bar("stage") as progress:
        assert progress is no_progress


def test_runners_report_each_unit_and_default_to_nothing() -> None:
    calls: list[tuple[int, int, str]] = []
    config = ReproduceConfig(trials=1)
    run_frontier(config, progress=lambda done, total, label: calls.append((done, total, label)))
    assert [c[0] for c in calls] == list(range(1, len(calls) + 1))
    assert all(total == len(calls) for _, total, _ in calls)
    assert any("inverse" in label for *_, label in calls)
