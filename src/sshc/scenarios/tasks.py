"""Building :class:`~sshc.scenarios.hands.HandTask` objects from synergy files and short specs.

Spec strings (the CLI's ``--synergy``): ``roc:NAME[,NAME...]`` (one control dimension per ROC
table, superposed around the shared open posture) and ``eigen:M`` (the first M eigengrasps).
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from typing import Literal, NamedTuple

import numpy as np

from sshc._validate import FloatArray
from sshc.scenarios.hands import HandKind, HandTask
from sshc.synergy.base import SynergyMap
from sshc.synergy.eigengrasp import EigenGraspSet, eigengrasp_synergy, read_eigengrasps
from sshc.synergy.roc import CombinedRocSynergy, Interpolation, RocTable, read_roc_tables

__all__ = [
    "FLEXION_JOINTS",
    "SynergySpec",
    "human20_task",
    "load_task",
    "mpl_task",
    "parse_synergy_spec",
    "path_reach",
]

#: Flexion joints (MCP, PIP, DIP of the four fingers) in both hands' joint orders.
FLEXION_JOINTS: tuple[int, ...] = (1, 2, 3, 5, 6, 7, 9, 10, 11, 13, 14, 15)
#: Margin kept from the joint limits when choosing the eigengrasp hands' open and closed ends, rad.
REACH_MARGIN = 0.1
#: How much of the in-limits reach the eigengrasp path uses at each end.
REACH_USE = 0.9


class SynergySpec(NamedTuple):
    """A parsed ``--synergy`` value: ``kind`` and either table names or a dimension count."""

    kind: Literal["roc", "eigen"]
    tables: tuple[str, ...]
    dims: int


def parse_synergy_spec(text: str) -> SynergySpec:
    """Parse ``roc:NAME[,NAME...]`` or ``eigen:M``; a ``ValueError`` says what is wrong."""
    kind, sep, rest = text.partition(":")
    kind = kind.strip().lower()
    if not sep or kind not in ("roc", "eigen"):
        raise ValueError(f"synergy {text!r}: expected 'roc:NAME[,NAME...]' or 'eigen:M'")
    if kind == "roc":
        names = tuple(n.strip() for n in rest.split(","))
        if not names or any(not n for n in names):
            raise ValueError(f"synergy {text!r}: empty ROC table name")
        if len(set(names)) != len(names):
            raise ValueError(f"synergy {text!r}: a ROC table is named twice")
        return SynergySpec("roc", names, len(names))
    try:
        dims = int(rest.strip())
    except ValueError:
        raise ValueError(f"synergy {text!r}: M must be a whole number") from None
    if dims < 1:
        raise ValueError(f"synergy {text!r}: M must be >= 1")
    return SynergySpec("eigen", (), dims)


def mpl_task(
    tables: dict[str, RocTable], names: Sequence[str], interpolation: Interpolation = "linear"
) -> HandTask:
    """The MPL hand in the superposed ROC space of ``names``.

    Open at ``p = 0``; the grasp path closes table 1 (``p = e_1``); the push and hold posture is
    table 1 at 0.5 and every other table at 0.25 (a mixed grasp, away from the waypoints at 1/3 and
    2/3 and from the closed end where the tables leave the joint limits).
    """
    missing = [n for n in names if n not in tables]
    if missing:
        raise ValueError(f"no ROC table named {missing}; available: {list(tables)}")
    g = CombinedRocSynergy([tables[n] for n in names], interpolation)
    m = g.n_controls
    closed = np.zeros(m)
    closed[0] = 1.0
    hold = np.full(m, 0.1)
    hold[0] = 0.4
    label = ",".join(names)
    return HandTask(f"mpl roc:{label}", "mpl", g, np.zeros(m), closed, hold)


def path_reach(
    g: SynergyMap, start: FloatArray, direction: FloatArray, margin: float, joints: Sequence[int]
) -> tuple[float, float]:
    """The interval of t with ``G(start + t direction)`` inside the control box and, for ``joints``,
    inside the joint limits shrunk by ``margin`` (G linear along the line; a joint that starts
    within ``margin`` of a limit may not approach it further). Other joints may meet their limits."""
    sel = list(joints)
    q0 = np.asarray(g(start), dtype=np.float64)[sel]
    dq = np.asarray(g(start + direction), dtype=np.float64)[sel] - q0
    lo, hi = -np.inf, np.inf
    box = g.control_box
    lower, upper = g.joint_limits.lower[sel], g.joint_limits.upper[sel]
    shrunk_lo, shrunk_hi = np.minimum(lower + margin, q0), np.maximum(upper - margin, q0)
    for a, d, lower, upper in (
        (q0, dq, shrunk_lo, shrunk_hi),
        (start, direction, box.lower, box.upper),
    ):
        moving = d != 0.0
        ends = np.stack([(lower - a)[moving] / d[moving], (upper - a)[moving] / d[moving]])
        lo, hi = max(lo, float(np.max(np.min(ends, axis=0)))), min(hi, float(np.min(np.max(ends, axis=0))))
    if not lo < 0.0 < hi:
        raise ValueError("path_reach: the start posture is outside the joint limits or the box")
    return lo, hi


def human20_task(eg_set: EigenGraspSet, dims: int, label: str = "eigen") -> HandTask:
    """The 20-DoF human hand in the space of its first ``dims`` eigengrasps.

    The grasp path runs along eigengrasp 1 through the origin posture, in the direction that flexes
    the fingers (``EG_1``'s flexion entries summed), from 90 % of the in-limits reach on the open side
    to 90 % on the closed side (the fingers' flexion limits shrunk by 0.1 rad; abduction and thumb
    joints may meet their limits on the way). The hold posture is the path's midpoint.
    """
    g = eigengrasp_synergy(eg_set, dims)
    m = g.n_controls
    e1 = np.zeros(m)
    flexion = float(np.sum(eg_set.directions[0, list(FLEXION_JOINTS)]))
    e1[0] = 1.0 if flexion >= 0.0 else -1.0
    origin = g.control_box.clip(np.zeros(m))
    t_open, t_closed = path_reach(g, origin, e1, REACH_MARGIN, FLEXION_JOINTS)
    open_p, closed_p = origin + REACH_USE * t_open * e1, origin + REACH_USE * t_closed * e1
    return HandTask(f"human20 {label}:{dims}", "human20", g, open_p, closed_p, 0.5 * (open_p + closed_p))


HAND_FOR_KIND: dict[str, HandKind] = {"roc": "mpl", "eigen": "human20"}


def load_task(
    path: str | os.PathLike[str], spec: SynergySpec, interpolation: Interpolation = "linear"
) -> HandTask:
    """Read ``path`` (a ROC file for ``roc:`` specs, an eigengrasp file for ``eigen:``) into a task.

    Raises
    ------
    ValueError
        Naming the file for a format error, unknown table names or too many eigengrasps.
    """
    where = os.fspath(path)
    try:
        if spec.kind == "roc":
            return mpl_task(read_roc_tables(path), spec.tables, interpolation)
        eg = read_eigengrasps(path)
        if spec.dims > eg.n_grasps:
            raise ValueError(f"eigen:{spec.dims} asks for more eigengrasps than the file's {eg.n_grasps}")
        return human20_task(eg, spec.dims)
    except OSError as exc:
        raise ValueError(f"{where}: cannot read ({exc.strerror})") from None
    except ValueError as exc:
        raise ValueError(f"{where}: {exc}") from None
