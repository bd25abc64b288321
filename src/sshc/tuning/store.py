"""The sweep's results: a Parquet dataset, one file per finished cell, written whole or not at all.

``DIR/cells/KEY.parquet`` holds one cell's tidy rows, one per seed and metric: ``cell``,
``point``, ``hand``, ``scenario``, ``seed``, ``metric``, ``value`` (NaN: an event that never
happened), then one column per swept setting (named as in the configuration file, e.g.
``filter.q_p_scale``), ``noise_sd``, ``version`` (the package's), ``utc_time`` (when the cell
finished) and ``seconds`` (its compute time). Each file is written beside its place and renamed
into it, so a killed sweep leaves only whole cells; the cells present are the ones done.
Needs ``pyarrow`` (the ``sweep`` extra), imported when a store is opened.
"""

from __future__ import annotations

import os
import tempfile
from collections.abc import Iterable
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from sshc.tuning.cells import Cell, CellResult

__all__ = ["FIXED_COLUMNS", "ResultStore"]

#: The columns every table has, in order (the settings columns come after ``value``).
FIXED_COLUMNS = ("cell", "point", "hand", "scenario", "seed", "metric", "value")
_TAIL = ("noise_sd", "version", "utc_time", "seconds")


def _pyarrow() -> tuple[Any, Any]:
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError:
        raise ValueError("sweep results need pyarrow: pip install 'sshc[sweep]'") from None
    return pa, pq


class ResultStore:
    """The results folder of a sweep (created if missing; a one-line error if it cannot be written)."""

    def __init__(self, folder: str | os.PathLike[str]) -> None:
        self.folder = Path(folder)
        self.cells = self.folder / "cells"
        self._pa, self._pq = _pyarrow()
        try:
            self.cells.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise ValueError(f"{self.folder}: cannot create the results folder ({exc.strerror})") from None
        if not os.access(self.cells, os.W_OK | os.X_OK):
            raise ValueError(f"{self.cells}: not writable")
        for stale in self.cells.glob(".*.tmp"):  # left by a killed run
            stale.unlink(missing_ok=True)

    def done(self) -> set[str]:
        """The keys of the cells whose results are here."""
        return {p.stem for p in self.cells.glob("*.parquet")}

    def path(self, key: str) -> Path:
        return self.cells / f"{key}.parquet"

    def rows(self, cell: Cell, result: CellResult) -> Any:
        """The cell's tidy rows as a ``pyarrow.Table``."""
        pa = self._pa
        metrics = result.metrics
        n_seeds, names = len(cell.seeds), list(metrics)
        count = n_seeds * len(names)
        columns: dict[str, Any] = {
            "cell": pa.array([cell.key] * count, pa.string()),
            "point": pa.array([cell.point] * count, pa.string()),
            "hand": pa.array([cell.hand] * count, pa.string()),
            "scenario": pa.array([cell.scenario] * count, pa.string()),
            "seed": pa.array([s for _ in names for s in cell.seeds], pa.int64()),
            "metric": pa.array([m for m in names for _ in cell.seeds], pa.string()),
            "value": pa.array([float(v) for m in names for v in metrics[m]], pa.float64()),
        }
        for name, value in cell.settings:
            columns[name] = pa.array([value] * count)
        columns["noise_sd"] = pa.array([cell.noise_sd] * count, pa.float64())
        columns["version"] = pa.array([result.version] * count, pa.string())
        columns["utc_time"] = pa.array([datetime.now(UTC).isoformat(timespec="seconds")] * count, pa.string())
        columns["seconds"] = pa.array([result.seconds] * count, pa.float64())
        return pa.table(columns)

    def write(self, cell: Cell, result: CellResult) -> None:
        """Write one finished cell (atomically: whole, or not at all)."""
        if result.key != cell.key:
            raise ValueError(f"result of cell {result.key} given for cell {cell.key}")
        table = self.rows(cell, result)
        fd, tmp = tempfile.mkstemp(prefix=f".{cell.key}.", suffix=".tmp", dir=self.cells)
        os.close(fd)
        try:
            self._pq.write_table(table, tmp)
            os.replace(tmp, self.path(cell.key))
        except BaseException:
            Path(tmp).unlink(missing_ok=True)
            raise

    def read(self, cells: Iterable[Cell]) -> Any:
        """The rows of ``cells`` (all of them must be done) as one ``pyarrow.Table``, in cell order."""
        tables = [self._pq.read_table(self.path(c.key)) for c in cells]
        if not tables:
            raise ValueError(f"{self.cells}: no cells to read")
        return self._pa.concat_tables(tables, promote_options="default")
