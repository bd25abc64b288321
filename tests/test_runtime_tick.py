"""The loop's cheap paths: the recording's kept rows, the status line's window, the frozen collector."""

from __future__ import annotations

import gc
import math

import numpy as np

from sshc.runtime.loop import frozen_gc
from sshc.runtime.recording import BACKLOG, DIAGNOSTICS, SCALARS, Recorder, read_recording
from sshc.runtime.timing import TickStats


def _rows(n: int, m: int, j: int, seed: int) -> list[tuple[list[float], ...]]:
    rng = np.random.default_rng(seed)
    out = []
    for k in range(n):
        cmd = rng.normal(size=m)
        if k % 4 == 1:
            cmd[0] = math.nan  # a missing command
        diag = [float(k % 2), 0.0, 0.0, 1.0, 2.0, 3.0, *rng.normal(size=4).tolist(), math.nan, -1.0]
        scalars = [float(k), 0.002 * k, float(rng.exponential(1e-4)), float(rng.exponential(1e-3)), 0.0]
        out.append((scalars, cmd, rng.normal(size=j), rng.normal(size=j), rng.normal(size=m), diag))
    return out


def _expected_lines(rows) -> list[str]:
    """Each row as ``repr`` of every value, comma-separated (the format's definition)."""
    return [
        ",".join(repr(float(v)) for v in [*s, *c.tolist(), *f.tolist(), *o.tolist(), *p.tolist(), *d])
        for s, c, f, o, p, d in rows
    ]


def test_kept_rows_are_written_as_repr_whatever_the_block_and_idle_time(tmp_path) -> None:
    rows = _rows(23, 2, 3, seed=4)
    path = tmp_path / "r.csv"
    rec = Recorder(path, {"hand": "test"}, 2, 3, capacity=4, flush_s=1e9)
    for k, row in enumerate(rows):
        rec.write(*row)
        if k % 3 == 0:
            rec.idle(-math.inf)  # no time left: nothing formatted
        elif k % 3 == 1:
            rec.idle(math.inf)  # all the time there is: everything kept
    rec.close({"ticks": len(rows)})
    lines = path.read_text().splitlines()
    assert lines[2:-1] == _expected_lines(rows)
    assert lines[-1].startswith("# end ")
    back = read_recording(path)
    want = np.array([[float(x) for x in line.split(",")] for line in _expected_lines(rows)])
    np.testing.assert_array_equal(back.data, want)  # NaN where NaN, the rest bit for bit
    assert back.data.shape == (len(rows), len(SCALARS) + 2 * 2 + 2 * 3 + len(DIAGNOSTICS))


def test_without_idle_time_the_backlog_stays_bounded(tmp_path) -> None:
    rows = _rows(3 * BACKLOG, 1, 2, seed=7)
    path = tmp_path / "r.csv"
    rec = Recorder(path, {}, 1, 2, flush_s=1e9)
    for row in rows:
        rec.write(*row)
        rec.idle(-math.inf)
        assert rec._kept <= BACKLOG
    rec.close()
    assert path.read_text().splitlines()[2:] == _expected_lines(rows)


def test_each_flush_writes_every_row_kept_so_far(tmp_path) -> None:
    rows = _rows(5, 1, 2, seed=5)
    path = tmp_path / "r.csv"
    rec = Recorder(path, {}, 1, 2, flush_s=0.0)  # flush at every row: what a crash leaves is all
    for k, row in enumerate(rows, start=1):
        rec.write(*row)
        assert path.read_text().splitlines()[2:] == _expected_lines(rows[:k])
    rec.close()
    assert read_recording(path).end is None  # no summary given: no end line


def test_the_status_window_is_the_newest_ticks_of_the_ring() -> None:
    rng = np.random.default_rng(6)
    for capacity, n in ((16, 10), (16, 16), (16, 41)):
        stats = TickStats(capacity)
        values = rng.exponential(1e-3, n)
        for k, v in enumerate(values):
            stats.add(0.002 * k, float(v), 0.0, overrun=bool(k % 5 == 0), missed=0)
        kept = values[-capacity:]
        whole = stats.summary(0.002)
        live = stats.live(0.002)
        assert live.latency_p99 == whole.latency_p99 and live.rate_hz == whole.rate_hz
        assert live.overruns == whole.overruns
        for newest in (1, 7, capacity, capacity + 5):
            got = stats.newest_latency(newest)
            np.testing.assert_array_equal(got, kept[-min(newest, kept.size) :])
            assert stats.live(0.002, newest).latency_p99 == np.percentile(got, 99)


def test_the_collector_is_frozen_only_while_the_loop_runs() -> None:
    before = gc.get_freeze_count()
    with frozen_gc():
        assert gc.get_freeze_count() > before
    assert gc.get_freeze_count() == 0
