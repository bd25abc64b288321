"""Control spaces of the physics scenarios: two ROC tables for the MPL-like hand, eigengrasps for Shadow.

MPL-like hand (:func:`mpl_pinch_synergy`): the paper's two dimensions built from MiniVIE tables.
Dimension 1 is a closing table ("Power Grasp" by default) on ``p1 in [0, 1]``; dimension 2 is a
single-finger table ("Middle") on ``p2 in [-1, 1]``, superposed with a gain:

``G(p) = C(p1) + gain * p2 * (S(1) - S(0))``

where ``C`` is the closing table and ``S`` the single-finger table (linear, two waypoints). As in
the paper's map ``(1 - p1 - p2, 1 - p1, -1 + p1)``, a negative ``p2`` extends the separated finger
against the closing motion and a positive one flexes it further. The MiniVIE "Middle" table moves
the middle MCP by 0.5 rad only; ``gain = 3`` lets dimension 2 undo the middle finger's share of the
full "Power Grasp" (1.34 rad at the MCP), which the pinch needs. The map is linear in ``p2`` and
piecewise linear in ``p1``; joints beyond their limits are clipped by
:class:`~sshc.synergy.limited.JointLimitedSynergy`.

Shadow hand (:func:`shadow_synergy`): a project-defined eigengrasp-style linear map
``q = q0 + W p`` over the 20 actuated joints, ``M = 2`` or ``3``: closing all fingers, separating
the middle finger, and (``M = 3``) thumb opposition.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

from sshc._validate import FloatArray, as_positive
from sshc.synergy.base import Box, SynergyMap
from sshc.synergy.limited import JointLimitedSynergy
from sshc.synergy.linear import LinearSynergy
from sshc.synergy.mpl import MPL_HAND_JOINT_NAMES, mpl_hand_limits_box
from sshc.synergy.roc import RocSynergy, RocTable

__all__ = [
    "MPL_CLOSING_TABLE",
    "MPL_SEPARATION_GAIN",
    "MPL_SEPARATION_TABLE",
    "SeparatedRocSynergy",
    "mpl_pinch_synergy",
    "shadow_synergy",
]

#: The closing and separating MiniVIE tables of the MPL-like hand's control space.
MPL_CLOSING_TABLE = "Power Grasp"
MPL_SEPARATION_TABLE = "Middle"
#: Gain on the separating table (see the module docstring).
MPL_SEPARATION_GAIN = 3.0


class SeparatedRocSynergy(SynergyMap):
    """``G(p) = C(p1) + gain * p2 * (S(1) - S(0))``: a closing table plus a signed single-finger table.

    Parameters
    ----------
    closing : RocTable
        Dimension 1, ``p1 in [0, 1]``.
    separating : RocTable
        Dimension 2, ``p2 in [-1, 1]``; only its end postures are used (a straight line).
    gain : float
        Scale of the separating direction.
    """

    def __init__(self, closing: RocTable, separating: RocTable, gain: float = MPL_SEPARATION_GAIN) -> None:
        self._closing = RocSynergy(closing)
        # The closing table's postures at its waypoints: piecewise-linear evaluation in one pass
        # (the same numbers as RocSynergy's per-joint numpy.interp, without its per-joint loop).
        self._w = np.asarray(closing.waypoints, dtype=np.float64)
        self._rows = np.stack([self._closing(np.array([w])) for w in self._w])
        self._slopes = np.diff(self._rows, axis=0) / np.diff(self._w)[:, None] if self._w.size > 1 else None
        sep = RocSynergy(separating)
        self._gain = as_positive("gain", gain)
        self._direction = self._gain * (sep(np.ones(1)) - sep(np.zeros(1)))
        self._direction.flags.writeable = False
        self._limits = mpl_hand_limits_box()
        self._box = Box(np.array([0.0, -1.0]), np.array([1.0, 1.0]))
        self.joint_names = MPL_HAND_JOINT_NAMES
        self.table_names = (closing.name, separating.name)

    @property
    def n_controls(self) -> int:
        return 2

    @property
    def n_joints(self) -> int:
        return len(MPL_HAND_JOINT_NAMES)

    @property
    def control_box(self) -> Box:
        return self._box

    @property
    def joint_limits(self) -> Box:
        return self._limits

    @property
    def direction(self) -> FloatArray:
        """Joint-space direction of dimension 2, ``gain * (S(1) - S(0))``, shape ``(20,)``."""
        return self._direction

    def _segment(self, x: FloatArray) -> tuple[FloatArray, np.ndarray]:
        """Positions clamped to the waypoint range and 0 to 1, and their (right-hand) segment index."""
        lo, hi = max(0.0, self._w[0]), min(1.0, self._w[-1])
        xc = np.clip(x, lo, hi)
        seg = np.clip(np.searchsorted(self._w, xc, side="right") - 1, 0, max(self._w.size - 2, 0))
        return xc, seg

    def _closing_values(self, x: FloatArray) -> FloatArray:
        if self._slopes is None:
            return np.tile(self._rows[0], (x.shape[0], 1))
        xc, seg = self._segment(x)
        return self._rows[seg] + (xc - self._w[seg])[:, None] * self._slopes[seg]

    def __call__(self, p: FloatArray) -> FloatArray:
        x = self.check_position(p)
        return self._closing_values(x[:1])[0] + x[1] * self._direction

    def evaluate_batch(self, p: FloatArray) -> FloatArray:
        x = np.asarray(p, dtype=np.float64).reshape(-1, 2)
        return self._closing_values(x[:, 0]) + x[:, 1:2] * self._direction

    def jacobian(self, p: FloatArray) -> FloatArray:
        x = self.check_position(p)
        col = np.zeros(self.n_joints)
        inside = self._w[0] <= x[0] <= self._w[-1]
        if self._slopes is not None and inside:
            col = self._slopes[self._segment(x[:1])[1][0]]
        return np.column_stack([col, self._direction])

    def __repr__(self) -> str:
        return f"SeparatedRocSynergy({self.table_names[0]!r}, {self.table_names[1]!r}, gain={self._gain:g})"


def mpl_pinch_synergy(
    tables: Mapping[str, RocTable],
    closing: str = MPL_CLOSING_TABLE,
    separating: str = MPL_SEPARATION_TABLE,
    gain: float = MPL_SEPARATION_GAIN,
) -> JointLimitedSynergy:
    """The MPL-like hand's 2-D control space from ROC tables (:func:`~sshc.synergy.roc.read_roc_tables`)."""
    missing = [n for n in (closing, separating) if n not in tables]
    if missing:
        raise KeyError(f"ROC tables {missing} not found; available: {sorted(tables)}")
    return JointLimitedSynergy(SeparatedRocSynergy(tables[closing], tables[separating], gain))


def shadow_synergy(
    joint_names: Sequence[str], lower: FloatArray, upper: FloatArray, dims: int = 2
) -> LinearSynergy:
    """An eigengrasp-style map for the Shadow hand's 20 actuated joints (names without ``robot0:``).

    ``p1 in [0, 1]`` closes every finger (MCP ``J2`` and the coupled ``J1`` of each finger, the
    little finger's metacarpal ``LFJ4``, thumb flexion ``THJ3``/``THJ1``/``THJ0``), ``p2 in [-1, 1]``
    extends (negative) or flexes the middle finger alone; with ``dims = 3``, ``p3 in [0, 1]``
    rotates the thumb into opposition (``THJ4``) and flexes its base (``THJ2``); with ``dims = 2``
    dimension 1 does that too (the 3-D map on ``p3 = p1``, which is how the scenarios drive it).
    The origin is the open hand with the thumb half opposed; the wrist stays at 0.
    """
    if dims not in (2, 3):
        raise ValueError(f"dims: expected 2 or 3, got {dims}")
    names = [n.removeprefix("robot0:") for n in joint_names]
    idx = {n: i for i, n in enumerate(names)}
    n = len(names)
    q0 = np.zeros(n)
    w = np.zeros((n, dims))

    def put(col: int, joint: str, value: float) -> None:
        if joint in idx:
            w[idx[joint], col] = value

    if "THJ4" in idx:
        q0[idx["THJ4"]] = 0.5
    if "THJ0" in idx:
        q0[idx["THJ0"]] = 0.0
    for f in ("FF", "MF", "RF", "LF"):
        put(0, f"{f}J2", 1.2)
        put(0, f"{f}J1", 1.0)
    put(0, "LFJ4", 0.3)
    put(0, "THJ3", 1.0)
    put(0, "THJ1", 0.4)
    put(0, "THJ0", -0.8)
    put(1, "MFJ2", 0.6)
    put(1, "MFJ1", 0.5)
    opposition = 2 if dims == 3 else 0  # with M = 2, dimension 1 opposes the thumb as it closes
    put(opposition, "THJ4", 0.5)
    put(opposition, "THJ2", 0.2)
    lo = np.array([0.0, -1.0, 0.0][:dims])
    hi = np.ones(dims)
    return LinearSynergy(q0, w, Box(lo, hi), Box(np.asarray(lower), np.asarray(upper)), joint_names=names)
