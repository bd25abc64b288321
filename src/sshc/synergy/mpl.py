"""Joint order and default joint limits of the Modular Prosthetic Limb (MPL) hand.

The MPL has 27 joints: 7 arm joints followed by 20 hand joints. MiniVIE numbers them from 1, so the
hand joints carry the ids 8..27 (0-based 7..26). The hand joints, in MiniVIE order, are the output
order of every MPL synergy map in this package. The default user limits are the MiniVIE values in
whole degrees; the package works in radians.
"""

from __future__ import annotations

import csv
import io
import math
import os
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from sshc._validate import FloatArray, as_vector
from sshc.synergy.base import Box, SynergyMap

__all__ = [
    "MPL_HAND_JOINT_IDS",
    "MPL_HAND_JOINT_NAMES",
    "MPL_HAND_LIMITS_DEG",
    "MPL_HAND_LIMITS_RAD",
    "MPL_N_ARM_JOINTS",
    "MPL_N_HAND_JOINTS",
    "MplJointLimits",
    "joints_outside_limits",
    "mpl_hand_limits_box",
    "read_joint_limits_csv",
]

#: Number of arm joints that precede the hand joints in the MPL joint order.
MPL_N_ARM_JOINTS: int = 7
#: Number of hand joints.
MPL_N_HAND_JOINTS: int = 20

#: The 20 hand joints in MiniVIE order (0-based MPL indices 7..26).
MPL_HAND_JOINT_NAMES: tuple[str, ...] = (
    "INDEX_AB_AD",
    "INDEX_MCP",
    "INDEX_PIP",
    "INDEX_DIP",
    "MIDDLE_AB_AD",
    "MIDDLE_MCP",
    "MIDDLE_PIP",
    "MIDDLE_DIP",
    "RING_AB_AD",
    "RING_MCP",
    "RING_PIP",
    "RING_DIP",
    "LITTLE_AB_AD",
    "LITTLE_MCP",
    "LITTLE_PIP",
    "LITTLE_DIP",
    "THUMB_CMC_AB_AD",
    "THUMB_CMC_FE",
    "THUMB_MCP",
    "THUMB_DIP",
)

#: 1-based MiniVIE ids of the hand joints, aligned with :data:`MPL_HAND_JOINT_NAMES`.
MPL_HAND_JOINT_IDS: tuple[int, ...] = tuple(
    range(MPL_N_ARM_JOINTS + 1, MPL_N_ARM_JOINTS + MPL_N_HAND_JOINTS + 1)
)

#: Default user limits ``(min, max)`` of the hand joints in degrees, aligned with the names.
MPL_HAND_LIMITS_DEG: tuple[tuple[float, float], ...] = (
    (-20.0, 0.0),
    (-40.0, 85.0),
    (0.0, 100.0),
    (0.0, 80.0),
    (-20.0, 0.0),
    (-40.0, 85.0),
    (0.0, 100.0),
    (0.0, 80.0),
    (0.0, 20.0),
    (-40.0, 85.0),
    (0.0, 100.0),
    (0.0, 80.0),
    (0.0, 20.0),
    (-40.0, 85.0),
    (0.0, 100.0),
    (0.0, 80.0),
    (8.0, 135.0),
    (8.0, 80.0),
    (8.0, 80.0),
    (-12.0, 60.0),
)

#: The same limits in radians.
MPL_HAND_LIMITS_RAD: tuple[tuple[float, float], ...] = tuple(
    (math.radians(lo), math.radians(hi)) for lo, hi in MPL_HAND_LIMITS_DEG
)


def mpl_hand_limits_box() -> Box:
    """The default MPL hand joint limits as a :class:`Box` in radians, shape ``(20,)`` each."""
    limits = np.array(MPL_HAND_LIMITS_RAD)
    return Box(limits[:, 0].copy(), limits[:, 1].copy())


@dataclass(frozen=True, eq=False)
class MplJointLimits:
    """Joint names and limits read from a joint-limit table.

    Attributes
    ----------
    names : tuple of str
        Joint names in file order, length J.
    lower_deg, upper_deg : ndarray, shape (J,)
        Limits in degrees, as stored in the file.
    """

    names: tuple[str, ...]
    lower_deg: FloatArray
    upper_deg: FloatArray

    @property
    def lower_rad(self) -> FloatArray:
        """Lower limits in radians, shape ``(J,)``."""
        return np.deg2rad(self.lower_deg)

    @property
    def upper_rad(self) -> FloatArray:
        """Upper limits in radians, shape ``(J,)``."""
        return np.deg2rad(self.upper_deg)

    def hand(self) -> MplJointLimits:
        """The 20 hand joints (rows 7..26 of a full 27-joint table)."""
        total = MPL_N_ARM_JOINTS + MPL_N_HAND_JOINTS
        if len(self.names) != total:
            raise ValueError(
                f"joint table: hand() needs all {total} MPL joints, the table has {len(self.names)}"
            )
        sl = slice(MPL_N_ARM_JOINTS, total)
        return MplJointLimits(self.names[sl], self.lower_deg[sl].copy(), self.upper_deg[sl].copy())

    def box(self) -> Box:
        """The limits as a :class:`Box` in radians."""
        return Box(self.lower_rad, self.upper_rad)


def read_joint_limits_csv(source: str | os.PathLike[str]) -> MplJointLimits:
    """Parse an MPL joint table with the columns ``index,name,min_deg,max_deg``.

    Parameters
    ----------
    source : str or path-like
        A file path, or the CSV text itself (recognised by containing a newline).

    Returns
    -------
    MplJointLimits
        Names and degree limits in file order. Indices must run 0, 1, 2, ... without gaps.

    Raises
    ------
    ValueError
        Naming the line and column for a missing header column, a wrong field count, a
        non-numeric or non-finite value, an out-of-sequence index, a duplicate name or
        ``min_deg > max_deg``.
    """
    if isinstance(source, str) and "\n" in source:
        text, where = source, "joint table"
    else:
        with open(source, encoding="utf-8", newline="") as fh:
            text = fh.read()
        where = os.fspath(source)
    rows = [row for row in csv.reader(io.StringIO(text)) if any(cell.strip() for cell in row)]
    if not rows:
        raise ValueError(f"{where}: empty joint table")
    header = [cell.strip() for cell in rows[0]]
    required = ("index", "name", "min_deg", "max_deg")
    missing = [col for col in required if col not in header]
    if missing:
        raise ValueError(f"{where}: header lacks column(s) {missing}; expected {list(required)}")
    col = {name: header.index(name) for name in required}
    names: list[str] = []
    lower: list[float] = []
    upper: list[float] = []
    for line_no, row in enumerate(rows[1:], start=2):
        if len(row) != len(header):
            raise ValueError(f"{where}, line {line_no}: {len(row)} fields, header has {len(header)}")
        cells = {key: row[i].strip() for key, i in col.items()}
        try:
            index = int(cells["index"])
        except ValueError:
            raise ValueError(f"{where}, line {line_no}: index {cells['index']!r} is not an integer") from None
        if index != len(names):
            raise ValueError(f"{where}, line {line_no}: index {index} out of sequence, expected {len(names)}")
        name = cells["name"]
        if not name:
            raise ValueError(f"{where}, line {line_no}: empty joint name")
        if name in names:
            raise ValueError(f"{where}, line {line_no}: duplicate joint name {name!r}")
        bounds = []
        for key in ("min_deg", "max_deg"):
            try:
                value = float(cells[key])
            except ValueError:
                raise ValueError(
                    f"{where}, line {line_no} ({name}): {key} {cells[key]!r} is not a number"
                ) from None
            if not math.isfinite(value):
                raise ValueError(f"{where}, line {line_no} ({name}): {key} is not finite")
            bounds.append(value)
        if bounds[0] > bounds[1]:
            raise ValueError(f"{where}, line {line_no} ({name}): min_deg {bounds[0]} > max_deg {bounds[1]}")
        names.append(name)
        lower.append(bounds[0])
        upper.append(bounds[1])
    if not names:
        raise ValueError(f"{where}: header only, no joints")
    return MplJointLimits(tuple(names), np.array(lower), np.array(upper))


def joints_outside_limits(g: SynergyMap, q: ArrayLike, tol: float = 0.0) -> dict[str, float]:
    """Which joints of a posture lie outside the map's joint limits, and by how much.

    Parameters
    ----------
    g : SynergyMap
        Supplies the joint names and limits.
    q : array_like, shape (N,)
        A posture in G's output units.
    tol : float
        Excursions up to ``tol`` are ignored.

    Returns
    -------
    dict of str to float
        Joint name to signed excursion: ``q - upper`` (> 0) above the limit, ``q - lower`` (< 0)
        below it. Empty if every joint is within limits.
    """
    q = as_vector("q", q, g.n_joints)
    lim = g.joint_limits
    excess = np.where(q > lim.upper, q - lim.upper, np.where(q < lim.lower, q - lim.lower, 0.0))
    return {g.joint_names[i]: float(excess[i]) for i in np.flatnonzero(np.abs(excess) > tol)}
