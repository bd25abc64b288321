"""The synergy maps of MiniVIE Reduced-Order Control (ROC) tables.

MiniVIE commands a grasp (:class:`~sshc.synergy.roc_tables.RocTable`) at position ``x`` by
per-joint linear interpolation between the waypoints around ``x``; a table that repeats a
waypoint's angles is flat on that interval. The tables and their reader are in
:mod:`sshc.synergy.roc_tables` (re-exported here).
"""

from __future__ import annotations

from bisect import bisect_left, bisect_right
from collections.abc import Mapping, Sequence
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike
from scipy.interpolate import PchipInterpolator

from sshc._validate import FloatArray, as_vector
from sshc.synergy.base import Box, SynergyMap
from sshc.synergy.mpl import (
    MPL_HAND_JOINT_NAMES,
    joints_outside_limits,
    mpl_hand_limits_box,
)
from sshc.synergy.roc_tables import FIRST_JOINT_ID, RocTable
from sshc.synergy.roc_tables import RocFormatError as RocFormatError
from sshc.synergy.roc_tables import read_roc_tables as read_roc_tables

# RocTable, RocFormatError and read_roc_tables are importable from here too (roc_tables).
__all__ = ["CombinedRocSynergy", "Interpolation", "RocSynergy", "joints_outside_limits"]

Interpolation = Literal["linear", "pchip"]


class RocSynergy(SynergyMap):
    """A one-dimensional synergy map ``G: [0, 1] -> R^20`` from one ROC table.

    The output is the 20 MPL hand joints in MiniVIE order (:data:`MPL_HAND_JOINT_NAMES`), in radians;
    joints the table does not list stay at ``rest_posture``. Positions outside [0, 1] (and outside
    the waypoint range) are clamped, so G is constant there and its Jacobian is 0.

    Parameters
    ----------
    table : RocTable
        The grasp.
    interpolation : {"linear", "pchip"}
        ``"linear"`` reproduces MiniVIE exactly (``numpy.interp`` per joint). Its Jacobian is
        one-sided: the right-hand slope for ``p`` in ``[w_i, w_{i+1})`` and the last segment's slope
        at ``p = 1``; it is exactly 0 on flat stretches. ``"pchip"`` uses a shape-preserving cubic
        (``scipy.interpolate.PchipInterpolator``) through the same waypoints, whose Jacobian is
        continuous; flat stretches stay flat and no joint overshoots its waypoint values.
    rest_posture : array_like, shape (20,), optional
        Angles of the joints the table does not list; zeros by default.
    """

    def __init__(
        self, table: RocTable, interpolation: Interpolation = "linear", rest_posture: ArrayLike | None = None
    ) -> None:
        if interpolation not in ("linear", "pchip"):
            raise ValueError(f"interpolation: expected 'linear' or 'pchip', got {interpolation!r}")
        n = len(MPL_HAND_JOINT_NAMES)
        rest = np.zeros(n) if rest_posture is None else as_vector("rest_posture", rest_posture, n)
        full = np.tile(rest, (table.waypoints.shape[0], 1))
        full[:, [j - FIRST_JOINT_ID for j in table.joint_ids]] = table.angles
        self._table = table
        self._interpolation: Interpolation = interpolation
        self._w = table.waypoints
        self._angles = full
        self._slopes = np.diff(full, axis=0) / np.diff(self._w)[:, None]
        # Python copies for one position at a time (a controller's step): the same arithmetic.
        self._w_list = [float(w) for w in self._w]
        self._range = (max(0.0, self._w_list[0]), min(1.0, self._w_list[-1]))
        self._pchip = PchipInterpolator(self._w, full, axis=0) if self._w.shape[0] > 1 else None
        self._dpchip = self._pchip.derivative() if self._pchip is not None else None
        self._limits = mpl_hand_limits_box()
        self.joint_names = MPL_HAND_JOINT_NAMES

    @property
    def n_controls(self) -> int:
        return 1

    @property
    def n_joints(self) -> int:
        return len(MPL_HAND_JOINT_NAMES)

    @property
    def control_box(self) -> Box:
        return Box(np.zeros(1), np.ones(1))

    @property
    def joint_limits(self) -> Box:
        return self._limits

    @property
    def table(self) -> RocTable:
        """The ROC table this map interpolates."""
        return self._table

    @property
    def interpolation(self) -> Interpolation:
        """``"linear"`` or ``"pchip"``."""
        return self._interpolation

    def _values(self, x: FloatArray) -> FloatArray:
        """Postures at positions ``x`` of shape ``(B,)``, shape ``(B, 20)``."""
        pchip = self._pchip if self._interpolation == "pchip" else None
        if pchip is None and x.shape[0] == 1:
            return self._linear_value(float(x[0]))  # clamps to the same range itself
        x = np.clip(x, max(0.0, self._w[0]), min(1.0, self._w[-1]))
        if pchip is None:
            return self._linear_values(x)
        return np.asarray(pchip(x), dtype=np.float64)

    def _linear_value(self, x: float) -> FloatArray:
        """:meth:`_linear_values` of one unclamped position, shape ``(1, 20)``, the same numbers."""
        w, last = self._w_list, len(self._w_list) - 1
        x = min(max(x, self._range[0]), self._range[1])
        if last == 0 or x == w[last]:
            return self._angles[last][None, :].copy()
        seg = min(bisect_right(w, x) - 1, last - 1)
        return (self._slopes[seg] * (x - w[seg]) + self._angles[seg])[None, :]

    def _linear_values(self, x: FloatArray) -> FloatArray:
        """``numpy.interp`` of every joint at once, bit for bit: one segment search for all joints.

        ``x`` is already clamped to the waypoint range; shape ``(B,)`` in, ``(B, 20)`` out.
        """
        last = self._w.shape[0] - 1
        if last == 0:
            return np.tile(self._angles[0], (x.shape[0], 1))
        seg = np.minimum(np.searchsorted(self._w, x, side="right") - 1, last - 1)
        # numpy.interp's own formula (slope * (x - x_j) + y_j) and its exact value at the last waypoint.
        out = self._slopes[seg] * (x - self._w[seg])[:, None] + self._angles[seg]
        out[x == self._w[last]] = self._angles[last]
        return out

    def _derivatives(self, x: FloatArray) -> FloatArray:
        """One-sided derivatives dG/dp at positions ``x`` of shape ``(B,)``, shape ``(B, 20)``."""
        if x.shape[0] == 1 and self._interpolation == "linear":
            return self._linear_derivative(float(x[0]))
        out = np.zeros((x.shape[0], self.n_joints))
        inside = (x >= self._w[0]) & (x <= self._w[-1]) & (x >= 0.0) & (x <= 1.0)
        if self._w.shape[0] < 2 or not np.any(inside):
            return out
        if self._interpolation == "pchip" and self._dpchip is not None:
            out[inside] = self._dpchip(x[inside])
            return out
        # Right-hand segment for p in [w_i, w_{i+1}); at p = 1 the segment ending at 1 (left-hand).
        seg = np.searchsorted(self._w, x, side="right") - 1
        at_top = x == 1.0
        seg[at_top] = np.searchsorted(self._w, x[at_top], side="left") - 1
        ok = inside & (seg >= 0) & (seg < self._w.shape[0] - 1)
        out[ok] = self._slopes[seg[ok]]
        return out

    def _linear_derivative(self, x: float) -> FloatArray:
        """:meth:`_derivatives` of one position (linear interpolation), shape ``(1, 20)``."""
        w, last = self._w_list, len(self._w_list) - 1
        if last == 0 or not (w[0] <= x <= w[last] and 0.0 <= x <= 1.0):
            return np.zeros((1, self.n_joints))
        seg = (bisect_left(w, x) if x == 1.0 else bisect_right(w, x)) - 1
        if seg < 0 or seg >= last:
            return np.zeros((1, self.n_joints))
        return self._slopes[seg][None, :].copy()

    def __call__(self, p: FloatArray) -> FloatArray:
        x = self.check_position(p)
        return self._values(x)[0]

    def jacobian(self, p: FloatArray) -> FloatArray:
        x = self.check_position(p)
        return self._derivatives(x)[0][:, None]

    def evaluate_batch(self, p: FloatArray) -> FloatArray:
        return self._values(np.asarray(p, dtype=np.float64).reshape(-1))

    def linearise_batch(self, p: FloatArray) -> tuple[FloatArray, FloatArray]:
        x = np.asarray(p, dtype=np.float64).reshape(-1)
        return self._values(x), self._derivatives(x)[:, :, None]

    def __repr__(self) -> str:
        return f"RocSynergy({self._table.name!r}, interpolation={self._interpolation!r})"


class CombinedRocSynergy(SynergyMap):
    """An M-dimensional map that superposes M ROC grasps around a shared open posture.

    ``G(p) = q_open + sum_m (R_m(p_m) - q_open)`` with ``q_open = R_1(0)``, the posture of the first
    table at 0, and ``R_m`` the :class:`RocSynergy` of table m. Since every table's deviation is
    taken from ``q_open``, ``G(0) = q_open`` exactly when all tables open to the same posture (as
    the MiniVIE tables do); otherwise their differences from ``q_open`` add to ``G(0)``.
    The control box is ``[0, 1]^M``; the Jacobian's column m is ``R_m'(p_m)`` (one-sided for linear
    tables, see :class:`RocSynergy`).

    G is not clipped to the joint limits: superposed grasps can leave them, and the controller clips
    its output. :meth:`joints_outside_limits` reports which joints do.

    Parameters
    ----------
    tables : sequence of RocTable
        The M grasps, in control-dimension order.
    interpolation : {"linear", "pchip"}
        Applied to every table.
    rest_posture : array_like, shape (20,), optional
        Angles of joints that a table does not list; zeros by default.
    """

    def __init__(
        self,
        tables: Sequence[RocTable],
        interpolation: Interpolation = "linear",
        rest_posture: ArrayLike | None = None,
    ) -> None:
        if len(tables) < 1:
            raise ValueError("tables: needs at least one ROC table")
        self._maps = tuple(RocSynergy(t, interpolation, rest_posture) for t in tables)
        self._open = self._maps[0](np.zeros(1))
        self._open.flags.writeable = False
        self._limits = mpl_hand_limits_box()
        self.joint_names = MPL_HAND_JOINT_NAMES

    @classmethod
    def from_names(
        cls,
        tables: Mapping[str, RocTable],
        names: Sequence[str],
        interpolation: Interpolation = "linear",
    ) -> CombinedRocSynergy:
        """Build from a table dictionary (as returned by :func:`read_roc_tables`) and M table names."""
        missing = [n for n in names if n not in tables]
        if missing:
            raise KeyError(f"ROC tables {missing} not found; available: {sorted(tables)}")
        return cls([tables[n] for n in names], interpolation)

    @property
    def n_controls(self) -> int:
        return len(self._maps)

    @property
    def n_joints(self) -> int:
        return len(MPL_HAND_JOINT_NAMES)

    @property
    def control_box(self) -> Box:
        return Box.uniform(self.n_controls, 0.0, 1.0)

    @property
    def joint_limits(self) -> Box:
        return self._limits

    @property
    def open_posture(self) -> FloatArray:
        """``q_open``, shape ``(20,)`` (read-only)."""
        return self._open

    @property
    def table_names(self) -> tuple[str, ...]:
        """Names of the M tables, in control-dimension order."""
        return tuple(m.table.name for m in self._maps)

    def evaluate_batch(self, p: FloatArray) -> FloatArray:
        p = np.asarray(p, dtype=np.float64)
        out = np.tile(self._open, (p.shape[0], 1))
        for i, g in enumerate(self._maps):
            out += g.evaluate_batch(p[:, i]) - self._open
        return out

    def __call__(self, p: FloatArray) -> FloatArray:
        return self.evaluate_batch(self.check_position(p)[None, :])[0]

    def jacobian(self, p: FloatArray) -> FloatArray:
        x = self.check_position(p)
        return np.column_stack([g.jacobian(x[i : i + 1])[:, 0] for i, g in enumerate(self._maps)])

    def linearise_batch(self, p: FloatArray) -> tuple[FloatArray, FloatArray]:
        """:meth:`evaluate_batch` and the Jacobian of every row, one segment search per table."""
        p = np.asarray(p, dtype=np.float64)
        out = np.tile(self._open, (p.shape[0], 1))
        jac = np.empty((p.shape[0], self.n_joints, self.n_controls))
        for i, g in enumerate(self._maps):
            value, slope = g.linearise_batch(p[:, i])
            out += value - self._open
            jac[:, :, i] = slope[:, :, 0]
        return out, jac

    def joints_outside_limits(self, p: ArrayLike, tol: float = 0.0) -> dict[str, float]:
        """Joints of ``G(p)`` outside the MPL limits, see :func:`joints_outside_limits`."""
        return joints_outside_limits(self, self(self.check_position(p)), tol)

    def __repr__(self) -> str:
        return f"CombinedRocSynergy({list(self.table_names)})"
