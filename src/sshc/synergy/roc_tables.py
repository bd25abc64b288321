"""MiniVIE Reduced-Order Control (ROC) tables: the grasps and their XML reader.

A ROC table is a grasp: a list of MPL joints and a few waypoints ``x`` in [0, 1] (0 = hand open,
1 = grasp closed), each with one angle in radians per listed joint. The synergy maps built from
tables are in :mod:`sshc.synergy.roc`.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from sshc._validate import FloatArray
from sshc.synergy.mpl import MPL_HAND_JOINT_IDS
from sshc.synergy.parsing import parse_float, parse_int
from sshc.synergy.xmlsource import XmlSource, parse_root

__all__ = ["FIRST_JOINT_ID", "RocFormatError", "RocTable", "read_roc_tables"]

FIRST_JOINT_ID, _LAST_ID = MPL_HAND_JOINT_IDS[0], MPL_HAND_JOINT_IDS[-1]


class RocFormatError(ValueError):
    """A ROC table file or table is malformed; the message names the table and the waypoint."""


def _short(raw: str | None, limit: int = 40) -> str:
    text = "" if raw is None else raw.strip()
    return repr(text if len(text) <= limit else text[:limit] + "...")


def _check_joint_ids(ids: Sequence[int], where: str) -> None:
    bad = [j for j in ids if not FIRST_JOINT_ID <= j <= _LAST_ID]
    if bad:
        raise RocFormatError(
            f"{where}: unknown joint ids {bad} (hand joints are {FIRST_JOINT_ID}..{_LAST_ID})"
        )
    if len(set(ids)) != len(ids):
        raise RocFormatError(f"{where}: joint ids repeat in {list(ids)}")


@dataclass(frozen=True, eq=False)
class RocTable:
    """One ROC grasp.

    Attributes
    ----------
    id : int
        The table's ``<id>``.
    name : str
        The table's ``<name>``, e.g. ``"Power Grasp"``.
    joint_ids : tuple of int, length J
        1-based MPL joint ids of the angle columns (hand joints are 8..27).
    waypoints : ndarray, shape (K,)
        Strictly increasing positions in [0, 1].
    angles : ndarray, shape (K, J)
        Joint angles in radians at each waypoint.
    """

    id: int
    name: str
    joint_ids: tuple[int, ...]
    waypoints: FloatArray
    angles: FloatArray

    def __post_init__(self) -> None:
        where = f"table {self.name!r}"
        ids = tuple(int(j) for j in self.joint_ids)
        _check_joint_ids(ids, where)
        w = np.array(self.waypoints, dtype=np.float64)
        a = np.array(self.angles, dtype=np.float64)
        if w.ndim != 1 or w.shape[0] < 1:
            raise RocFormatError(f"{where}: waypoints must be a non-empty (K,) vector, got shape {w.shape}")
        if a.shape != (w.shape[0], len(ids)):
            raise RocFormatError(f"{where}: angles have shape {a.shape}, expected {(w.shape[0], len(ids))}")
        if not (np.all(np.isfinite(w)) and np.all(np.isfinite(a))):
            raise RocFormatError(f"{where}: waypoints and angles must be finite")
        if np.any(w < 0.0) or np.any(w > 1.0):
            raise RocFormatError(f"{where}: waypoints must lie in [0, 1], got {w.tolist()}")
        if np.any(np.diff(w) <= 0.0):
            raise RocFormatError(f"{where}: waypoints must be strictly increasing, got {w.tolist()}")
        w.flags.writeable = False
        a.flags.writeable = False
        object.__setattr__(self, "joint_ids", ids)
        object.__setattr__(self, "waypoints", w)
        object.__setattr__(self, "angles", a)

    def posture(self, x: float) -> FloatArray:
        """Per-joint linear interpolation at ``x`` (clamped to the waypoint range), shape ``(J,)``."""
        return np.array(
            [np.interp(x, self.waypoints, self.angles[:, j]) for j in range(self.angles.shape[1])]
        )

    def __repr__(self) -> str:
        k, j = self.angles.shape
        return f"RocTable(id={self.id}, name={self.name!r}, J={j}, K={k})"


def _child_text(elem: ET.Element, tag: str, where: str) -> str:
    found = elem.findall(tag)
    if not found:
        raise RocFormatError(f"{where}: missing <{tag}>")
    if len(found) > 1:
        raise RocFormatError(f"{where}: more than one <{tag}>")
    text = (found[0].text or "").strip()
    if not text:
        raise RocFormatError(f"{where}: empty <{tag}>")
    return text


def _parse_float(raw: str, what: str, where: str) -> float:
    try:
        value = parse_float(raw)
    except ValueError:
        raise RocFormatError(f"{where}: {what} {_short(raw)} is not a number") from None
    if not np.isfinite(value):
        raise RocFormatError(f"{where}: {what} {_short(raw)} is not finite")
    return value


def _parse_table(elem: ET.Element, position: int) -> RocTable:
    where = f"table #{position}"
    name = _child_text(elem, "name", where)
    where = f"table {name!r}"
    id_text = _child_text(elem, "id", where)
    try:
        table_id = parse_int(id_text)
    except ValueError:
        raise RocFormatError(f"{where}: <id> {_short(id_text)} is not an integer") from None
    joint_ids = []
    for token in _child_text(elem, "joints", where).split(","):
        try:
            joint_ids.append(parse_int(token))
        except ValueError:
            raise RocFormatError(f"{where}: joint id {_short(token)} in <joints> is not an integer") from None
    _check_joint_ids(joint_ids, where)
    points = elem.findall("waypoint")
    if not points:
        raise RocFormatError(f"{where}: no <waypoint>")
    waypoints: list[float] = []
    rows: list[list[float]] = []
    for k, point in enumerate(points):
        raw = point.get("index")
        wp = f"{where}, waypoint #{k}"
        if raw is None:
            raise RocFormatError(f"{wp}: missing index attribute")
        wp = f"{where}, waypoint #{k} (index={_short(raw)})"
        x = _parse_float(raw, "index", wp)
        if not 0.0 <= x <= 1.0:
            raise RocFormatError(f"{wp}: index outside [0, 1]")
        if waypoints and x == waypoints[-1]:
            raise RocFormatError(f"{wp}: duplicate index, same as waypoint #{k - 1}")
        if waypoints and x < waypoints[-1]:
            raise RocFormatError(
                f"{wp}: waypoints not sorted, index below waypoint #{k - 1} ({waypoints[-1]})"
            )
        tokens = _child_text(point, "angles", wp).split(",")
        if len(tokens) != len(joint_ids):
            raise RocFormatError(f"{wp}: <angles> has {len(tokens)} values, <joints> lists {len(joint_ids)}")
        rows.append([_parse_float(t, f"angle {j}", wp) for j, t in enumerate(tokens)])
        waypoints.append(x)
    return RocTable(table_id, name, tuple(joint_ids), np.array(waypoints), np.array(rows))


def read_roc_tables(source: XmlSource) -> dict[str, RocTable]:
    """Read a MiniVIE ``<roc_tables>`` document.

    Parameters
    ----------
    source : str, bytes, path-like or xml.etree.ElementTree.Element
        A file path, the XML text itself (a string starting with ``<`` after whitespace, or bytes;
        the encoding from a byte-order mark or the XML declaration, else UTF-8), or a parsed root.
        Numbers are plain decimal text (``1_4`` is refused).
        Only ``<id>``, ``<name>``, ``<joints>`` and each waypoint's ``index`` and ``<angles>`` are read;
        ``<impedance>`` is unused by MiniVIE and ignored.

    Returns
    -------
    dict of str to RocTable
        Keyed by table name, in file order.

    Raises
    ------
    RocFormatError
        One line naming the table and the waypoint: XML that is not well-formed, a wrong root tag,
        missing or repeated elements, non-numeric or non-finite values, unsorted or duplicate waypoints,
        waypoints outside [0, 1], angle counts that differ from the joint list, joint ids outside
        8..27, or duplicate table names or ids. Tables without a usable name and waypoints are named by
        their position, counted from 0 (``table #2``, ``waypoint #1``). Nothing is returned for a
        malformed file.
    """
    root = parse_root(source, "roc_tables", RocFormatError, "roc tables")
    elems = root.findall("table")
    if not elems:
        raise RocFormatError("roc tables: no <table>")
    tables: dict[str, RocTable] = {}
    ids: set[int] = set()
    for position, elem in enumerate(elems):
        table = _parse_table(elem, position)
        if table.name in tables:
            raise RocFormatError(f"table {table.name!r}: name used by an earlier table")
        if table.id in ids:
            raise RocFormatError(f"table {table.name!r}: id {table.id} used by an earlier table")
        tables[table.name] = table
        ids.add(table.id)
    return tables
