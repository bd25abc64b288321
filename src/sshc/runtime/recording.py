"""One self-describing CSV file per session, written as it runs.

Line 1 is ``# sshc-recording {json}`` (the format version, the configuration, the joint and
column names); line 2 the column names; then one row per tick, floats written with ``repr`` so
that they read back bit for bit (``nan`` for a missing input). A tick's row is kept as numbers
and formatted later, in the loop's idle time (:meth:`Recorder.idle`) or at the latest when the
file is flushed, at least every ``flush_s`` seconds, so a crash loses at most that much; a clean
close adds ``# end {json}`` with the session's summary. ``numpy.loadtxt(path, delimiter=",",
skiprows=2)`` and ``pandas.read_csv(path, comment="#")`` both read it.
"""

from __future__ import annotations

import itertools
import json
import os
import time
from pathlib import Path
from typing import Any, NamedTuple, TextIO

import numpy as np

from sshc._validate import FloatArray

__all__ = ["FORMAT", "Recorder", "Recording", "column_names", "read_recording"]

FORMAT = "sshc-recording"
VERSION = 2
#: Per-tick scalars before the vectors.
SCALARS = ("tick", "t_s", "jitter_s", "latency_s", "late_send")
#: Per-tick diagnostics after the vectors; from version 2 the controller's innovation diagnostics
#: (:data:`sshc.diagnostics.live.NIS_COLUMNS`: NIS and dof of the feedback and command blocks,
#: and the window flags; NaN for a controller that does not report them).
DIAGNOSTICS = (
    "watchdog",
    "hold",
    "feedback_missing",
    "commands_missing",
    "source_dropped",
    "link_dropped",
    "nis_fb",
    "dof_fb",
    "nis_cmd",
    "dof_cmd",
    "nis_fb_flag",
    "nis_cmd_flag",
)


#: Kept rows beyond which :meth:`Recorder.idle` formats one even without time left.
BACKLOG = 16


def column_names(n_controls: int, n_joints: int) -> list[str]:
    """Columns: scalars, ``cmd_m`` (the command the controller got), ``fb_j`` (its feedback),
    ``out_j`` (the joint command sent), ``pos_m`` (its control-space estimate), diagnostics."""
    return [
        *SCALARS,
        *(f"cmd_{m}" for m in range(n_controls)),
        *(f"fb_{j}" for j in range(n_joints)),
        *(f"out_{j}" for j in range(n_joints)),
        *(f"pos_{m}" for m in range(n_controls)),
        *DIAGNOSTICS,
    ]


class Recorder:
    """Writes a recording; ``path`` must not exist (a session is never overwritten).

    :meth:`write` keeps a tick's numbers in a preallocated block of ``capacity`` rows;
    :meth:`idle` formats kept rows while there is time, :meth:`drain` all of them. Rows are
    formatted (all of them) and the file flushed when ``flush_s`` has passed since the last
    flush, and when the block is full.
    """

    def __init__(
        self,
        path: str | os.PathLike[str],
        metadata: dict[str, Any],
        n_controls: int,
        n_joints: int,
        *,
        flush_s: float = 1.0,
        capacity: int = 1024,
    ) -> None:
        self.path = Path(path)
        self.columns = column_names(n_controls, n_joints)
        self.n_controls, self.n_joints = n_controls, n_joints
        head = {"format": FORMAT, "version": VERSION, **metadata, "columns": self.columns}
        try:
            self._fh: TextIO | None = open(self.path, "x", encoding="utf-8", newline="\n")  # noqa: SIM115
        except FileExistsError:
            raise ValueError(f"recording.path: {self.path} exists; a session is never overwritten") from None
        except OSError as exc:
            raise ValueError(f"recording.path: cannot create {self.path} ({exc.strerror})") from None
        self._fh.write(f"# {FORMAT} {json.dumps(head, allow_nan=True)}\n")
        self._fh.write(",".join(self.columns) + "\n")
        self._fh.flush()
        self.flush_s = float(flush_s)
        self._flushed = time.monotonic()
        self.rows = 0
        # Column slices of one row: scalars, cmd, fb, out, pos, diagnostics.
        edges = np.cumsum([0, len(SCALARS), n_controls, n_joints, n_joints, n_controls, len(DIAGNOSTICS)])
        self._slices = [slice(int(a), int(b)) for a, b in itertools.pairwise(edges)]
        self._block = np.empty((max(int(capacity), 1), len(self.columns)))
        self._head, self._kept = 0, 0  # the block's rows head..head+kept are not yet formatted
        self._line = ",".join(["%r"] * len(self.columns)) + "\n"

    def write(
        self,
        scalars: list[float],
        cmd: FloatArray,
        fb: FloatArray,
        out: FloatArray,
        pos: FloatArray,
        diagnostics: list[float],
    ) -> None:
        """Append one tick (vectors of lengths M, N, N, M; one value per :data:`DIAGNOSTICS`)."""
        if self._fh is None:
            return
        if len(diagnostics) != len(DIAGNOSTICS):
            raise ValueError(f"diagnostics: expected {len(DIAGNOSTICS)} values, got {len(diagnostics)}")
        end = self._head + self._kept
        if end == self._block.shape[0]:  # the block is full up to its end
            if self._head:
                self._block[: self._kept] = self._block[self._head : end]
                self._head, end = 0, self._kept
            else:
                self.drain()
                end = 0
        row = self._block[end]
        s = self._slices
        row[s[0]], row[s[1]], row[s[2]] = scalars, cmd, fb
        row[s[3]], row[s[4]], row[s[5]] = out, pos, diagnostics
        self._kept += 1
        self.rows += 1
        now = time.monotonic()
        if now - self._flushed >= self.flush_s:
            self.drain()
            self._fh.flush()
            self._flushed = now

    def idle(self, until: float) -> None:
        """Format kept rows, oldest first, while ``time.perf_counter()`` is before ``until``; with
        no time left and :data:`BACKLOG` rows kept, one row anyway (the backlog stays bounded)."""
        if not self._kept or self._fh is None:
            return
        clock, line, head = time.perf_counter, self._line, self._head
        rows = self._block
        lines = []
        n = 1 if self._kept >= BACKLOG else 0
        if n:
            lines.append(line % tuple(rows[head].tolist()))
        while n < self._kept and clock() < until:
            lines.append(line % tuple(rows[head + n].tolist()))
            n += 1
        if n:
            self._fh.write("".join(lines))
            self._taken(n)

    def drain(self) -> None:
        """Format every kept row."""
        if self._kept and self._fh is not None:
            head, end = self._head, self._head + self._kept
            line = self._line
            self._fh.write("".join([line % tuple(r) for r in self._block[head:end].tolist()]))
            self._taken(self._kept)

    def _taken(self, n: int) -> None:
        self._kept -= n
        self._head = self._head + n if self._kept else 0

    def close(self, summary: dict[str, Any] | None = None) -> None:
        """Write the kept rows and the end line (when given a summary) and close; safe to call twice."""
        if self._fh is None:
            return
        self.drain()
        if summary is not None:
            self._fh.write(f"# end {json.dumps(summary, allow_nan=True, default=float)}\n")
        self._fh.close()
        self._fh = None


class Recording(NamedTuple):
    """A recording read back: ``metadata`` (line 1), ``data`` ``(T, C)`` float64, ``columns``
    (C names), ``end`` (the end summary, None if the session did not close cleanly)."""

    metadata: dict[str, Any]
    columns: list[str]
    data: FloatArray
    end: dict[str, Any] | None

    def column(self, name: str) -> FloatArray:
        return self.data[:, self.columns.index(name)]

    def block(self, prefix: str) -> FloatArray:
        """The columns ``prefix_0, prefix_1, ...`` as ``(T, k)``."""
        idx = [
            i
            for i, c in enumerate(self.columns)
            if c.rsplit("_", 1)[0] == prefix and c[len(prefix) + 1 :].isdigit()
        ]
        return self.data[:, idx]


def read_recording(path: str | os.PathLike[str]) -> Recording:
    """Read a recording; ``ValueError`` naming the file and line for anything malformed.

    A last row cut short by a crash is left out.
    """
    where = os.fspath(path)
    try:
        lines = Path(path).read_text(encoding="utf-8").splitlines()
    except (OSError, UnicodeDecodeError) as exc:
        raise ValueError(f"{where}: cannot read ({exc})") from None
    prefix = f"# {FORMAT} "
    if not lines or not lines[0].startswith(prefix):
        raise ValueError(f"{where}, line 1: not an sshc recording (expected '{prefix}{{json}}')")
    try:
        metadata = json.loads(lines[0][len(prefix) :])
    except json.JSONDecodeError as exc:
        raise ValueError(f"{where}, line 1: bad metadata ({exc})") from None
    if len(lines) < 2:
        raise ValueError(f"{where}: no column header")
    columns = lines[1].split(",")
    if columns != metadata.get("columns"):
        raise ValueError(f"{where}, line 2: the column header differs from the metadata's columns")
    rows: list[list[float]] = []
    end = None
    body = lines[2:]
    for i, line in enumerate(body, start=3):
        if line.startswith("# end "):
            end = json.loads(line[6:])
            continue
        cells = line.split(",")
        if len(cells) != len(columns):
            if i == len(body) + 2:  # a last row cut short
                break
            raise ValueError(f"{where}, line {i}: {len(cells)} fields, expected {len(columns)}")
        try:
            rows.append([float(c) for c in cells])
        except ValueError:
            if i == len(body) + 2:
                break
            raise ValueError(f"{where}, line {i}: a field is not a number") from None
    data = np.array(rows, dtype=np.float64).reshape(len(rows), len(columns))
    return Recording(metadata, columns, data, end)
