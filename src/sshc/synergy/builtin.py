"""A built-in synergy space for the MPL-like hand, defined by this project (no data files needed).

The ROC tables of MiniVIE and GraspIt!'s eigengrasps belong to other projects and are not shipped
with sshc. So that every MPL command runs on a fresh install, this module defines four postures of
its own, in MPL joint order (:data:`~sshc.synergy.mpl.MPL_HAND_JOINT_NAMES`) and inside the MPL
joint limits (:data:`~sshc.synergy.mpl.MPL_HAND_LIMITS_DEG`), and three ROC-style tables that move
between them (angles in degrees below; the tables hold radians):

============  =====================================================================================
posture       fingers (AB_AD, MCP, PIP, DIP) and thumb (CMC_AB_AD, CMC_FE, MCP, DIP)
============  =====================================================================================
open          fingers slightly flexed (MCP, PIP, DIP 5), spread a little; thumb beside the palm
              (20, 15, 12, 5)
power         all fingers wrapped (75, 85, 65), thumb opposed over them (75, 45, 40, 30); half way
              (at 0.5) the fingers are at (40, 45, 35) and the thumb at (50, 30, 25, 15)
tip           index and thumb tips meet (index 45, 50, 25; thumb 95, 40, 30, 20); the other three
              fingers curl out of the way (70, 80, 60)
middle        only the middle finger flexes (40, 35, 30)
============  =====================================================================================

The tables share the names of the MiniVIE tables they stand in for, so that the default specs
(``roc:Power Grasp,Tip Grasp``) and the MuJoCo hand's control space (``Power Grasp`` closing,
``Middle`` separating) work unchanged: ``"Power Grasp"`` (open -> half -> power at 0, 0.5, 1),
``"Tip Grasp"`` (open -> tip at 0, 1) and ``"Middle"`` (open -> middle at 0, 1). Every table starts
at the same open posture, as :class:`~sshc.synergy.roc.CombinedRocSynergy` expects. The numbers are
this project's choice of plausible grasps, not measurements.
"""

from __future__ import annotations

import numpy as np

from sshc.synergy.mpl import MPL_HAND_JOINT_IDS, MPL_HAND_LIMITS_DEG
from sshc.synergy.roc import CombinedRocSynergy, RocTable

__all__ = ["BUILTIN_NAME", "BUILTIN_POSTURES_DEG", "builtin_roc_synergy", "builtin_roc_tables"]

#: How outputs name the built-in space where a file name would go.
BUILTIN_NAME = "builtin"

_OPEN = (-5, 5, 5, 5, -2, 5, 5, 5, 2, 5, 5, 5, 5, 5, 5, 5, 20, 15, 12, 5)

#: The postures in degrees, MPL hand joint order (20 values each).
BUILTIN_POSTURES_DEG: dict[str, tuple[float, ...]] = {
    "open": _OPEN,
    "power_half": (-8, 40, 45, 35, -3, 40, 45, 35, 4, 40, 45, 35, 8, 40, 45, 35, 50, 30, 25, 15),
    "power": (-10, 75, 85, 65, -4, 75, 85, 65, 6, 75, 85, 65, 10, 75, 85, 65, 75, 45, 40, 30),
    "tip": (-5, 45, 50, 25, -2, 70, 80, 60, 2, 70, 80, 60, 5, 70, 80, 60, 95, 40, 30, 20),
    "middle": (-5, 5, 5, 5, -2, 40, 35, 30, 2, 5, 5, 5, 5, 5, 5, 5, 20, 15, 12, 5),
}

_TABLES: tuple[tuple[int, str, tuple[float, ...], tuple[str, ...]], ...] = (
    (1, "Power Grasp", (0.0, 0.5, 1.0), ("open", "power_half", "power")),
    (2, "Tip Grasp", (0.0, 1.0), ("open", "tip")),
    (3, "Middle", (0.0, 1.0), ("open", "middle")),
)


def _check_limits() -> None:
    for name, posture in BUILTIN_POSTURES_DEG.items():
        for j, (value, (lo, hi)) in enumerate(zip(posture, MPL_HAND_LIMITS_DEG, strict=True)):
            if not lo <= value <= hi:
                raise AssertionError(f"built-in posture {name!r}: joint {j} at {value} outside [{lo}, {hi}]")


def builtin_roc_tables() -> dict[str, RocTable]:
    """The built-in tables ``"Power Grasp"``, ``"Tip Grasp"`` and ``"Middle"``, keyed by name, as
    :func:`~sshc.synergy.roc.read_roc_tables` returns a file's tables (angles in radians, all 20
    hand joints listed)."""
    _check_limits()
    tables = {}
    for table_id, name, waypoints, postures in _TABLES:
        angles = np.radians(np.array([BUILTIN_POSTURES_DEG[p] for p in postures], dtype=np.float64))
        tables[name] = RocTable(table_id, name, MPL_HAND_JOINT_IDS, np.array(waypoints), angles)
    return tables


def builtin_roc_synergy(names: tuple[str, ...] = ("Power Grasp", "Tip Grasp")) -> CombinedRocSynergy:
    """The superposed map of the built-in tables ``names`` (``G(0)`` is the open posture)."""
    tables = builtin_roc_tables()
    missing = [n for n in names if n not in tables]
    if missing:
        raise ValueError(f"built-in space: no table named {missing}; available: {list(tables)}")
    return CombinedRocSynergy([tables[n] for n in names])
