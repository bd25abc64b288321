"""Covariance sharing in a batch: one covariance per group of members whose Riccati recursions coincide.

For a map with a constant Jacobian (a :class:`~sshc.synergy.linear.LinearSynergy`) and a fixed ``Q``
(no adaptive process noise), the EKF's covariance recursion ``P -> F P F^T + Q -> P - P H^T S^{-1} H
P`` does not depend on the data: two members with the same ``Q``, ``R`` and the same covariance keep
the same covariance forever, whatever their feedback and commands, and the projection of the mean
onto the control box leaves the covariance alone. Such members can share one covariance (and one
gain); only their means need per-member work, ``x += K (z - h)``.

:class:`CovarianceGroups` is that sharing made explicit: a member -> group index plus, for checking,
the ``Q`` and ``R`` blocks each group was formed with. A :class:`~sshc.estimation.batched.BatchedState`
with groups holds one covariance per group (``P`` of shape ``(G, n, n)``); without groups, one per
member. :func:`share_covariances` forms the groups (members are grouped only when their ``Q``, ``R``
and covariance are identical bit for bit, and only when the model allows it: see
:func:`covariance_sharable`); :func:`expand_covariances` goes back to one covariance per member.
"""

from __future__ import annotations

import weakref
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from sshc._validate import FloatArray
from sshc.estimation.fast_plan import IndexArray
from sshc.synergy.linear import LinearSynergy

if TYPE_CHECKING:  # pragma: no cover - import cycle at run time
    from sshc.estimation.batched import BatchedParams, BatchedState

__all__ = [
    "CovarianceGroups",
    "covariance_sharable",
    "expand_covariances",
    "member_covariance",
    "share_covariances",
]


@dataclass(frozen=True, eq=False)
class CovarianceGroups:
    """Which batch members share a covariance.

    Parameters
    ----------
    index : array_like of int, shape (B,)
        Group of each member, in ``0 .. G-1``; every group has at least one member.
    q_value, r_value : ndarray, shapes (G, K_q) and (G, K_r)
        The ``Q`` and ``R`` blocks of each group (as in
        :attr:`~sshc.estimation.batched.BatchedParams.q_value`). A step checks that every member's
        own blocks equal its group's, so a state cannot silently be stepped with other parameters.

    Attributes
    ----------
    representative : ndarray of intp, shape (G,)
        The first member of each group.
    members : tuple of (slice or ndarray of intp)
        Each group's members, in order; a slice where they are contiguous.
    """

    index: IndexArray
    q_value: FloatArray
    r_value: FloatArray
    representative: IndexArray = field(init=False, repr=False)
    members: tuple[slice | IndexArray, ...] = field(init=False, repr=False)

    def __post_init__(self) -> None:
        index = np.array(self.index, dtype=np.intp)
        if index.ndim != 1 or index.size == 0:
            raise ValueError(f"index: expected a non-empty 1-D array, got shape {index.shape}")
        n_groups = int(index.max()) + 1
        if index.min() < 0 or np.unique(index).size != n_groups:
            raise ValueError("index: groups must be numbered 0 .. G-1, each with a member")
        q_value, r_value = np.array(self.q_value, dtype=np.float64), np.array(self.r_value, dtype=np.float64)
        if q_value.shape[0] != n_groups or r_value.shape[0] != n_groups:
            raise ValueError(
                f"q_value, r_value: expected {n_groups} rows, got {q_value.shape[0]}, {r_value.shape[0]}"
            )
        members: list[slice | IndexArray] = []
        for g in range(n_groups):
            rows = np.flatnonzero(index == g)
            contiguous = rows[-1] - rows[0] + 1 == rows.size
            members.append(slice(int(rows[0]), int(rows[-1]) + 1) if contiguous else rows)
        representative = np.array([np.flatnonzero(index == g)[0] for g in range(n_groups)], dtype=np.intp)
        for name, value in (("index", index), ("q_value", q_value), ("r_value", r_value)):
            value.flags.writeable = False
            object.__setattr__(self, name, value)
        representative.flags.writeable = False
        object.__setattr__(self, "representative", representative)
        object.__setattr__(self, "members", tuple(members))

    @property
    def size(self) -> int:
        """G, the number of groups."""
        return int(self.representative.shape[0])

    def check(self, bparams: BatchedParams) -> None:
        """Raise ValueError unless ``bparams`` has B members whose ``Q`` and ``R`` are their group's.

        Both objects are immutable, so a pair that passed is remembered (weakly) and not checked again.
        """
        checked = _CHECKED.get(self)
        if checked is not None and checked() is bparams:
            return
        if self.index.shape[0] != bparams.size:
            raise ValueError(f"groups: cover {self.index.shape[0]} members, the batch has {bparams.size}")
        if not (
            np.array_equal(bparams.q_value, self.q_value[self.index])
            and np.array_equal(bparams.r_value, self.r_value[self.index])
        ):
            raise ValueError("groups: a member's Q or R differs from the group it shares a covariance with")
        _CHECKED[self] = weakref.ref(bparams)


# groups -> the params they were last checked against (weakly on both sides).
_CHECKED: weakref.WeakKeyDictionary[CovarianceGroups, weakref.ReferenceType[Any]] = (
    weakref.WeakKeyDictionary()
)


def covariance_sharable(bparams: BatchedParams) -> bool:
    """True if the covariance recursion is data-independent: constant Jacobian and fixed ``Q``.

    That is a :class:`~sshc.synergy.linear.LinearSynergy` whose ``jacobian`` is not overridden,
    and no adaptive process noise.
    """
    g = bparams.synergy
    linear = isinstance(g, LinearSynergy) and type(g).jacobian is LinearSynergy.jacobian
    return linear and bparams.adaptive is None


def member_covariance(bstate: BatchedState, index: int) -> FloatArray:
    """The covariance of batch member ``index`` (a view into ``bstate.P``)."""
    groups = bstate.groups
    return bstate.P[index if groups is None else int(groups.index[index])]


def expand_covariances(bstate: BatchedState) -> BatchedState:
    """The same state with one covariance per member (``P`` of shape ``(B, n, n)``, no groups)."""
    if bstate.groups is None:
        return bstate
    return bstate._replace(P=bstate.P[bstate.groups.index], groups=None)


def share_covariances(bparams: BatchedParams, bstate: BatchedState) -> BatchedState:
    """Group the members whose ``Q``, ``R`` and covariance are identical, one covariance per group.

    Raises
    ------
    ValueError
        If the model does not allow sharing (see :func:`covariance_sharable`).
    """
    if not covariance_sharable(bparams):
        raise ValueError(
            "share_covariances: needs a linear map with a constant Jacobian and no adaptive process noise"
        )
    b = bparams.size
    keys: dict[bytes, int] = {}
    index = np.empty(b, dtype=np.intp)
    for i in range(b):
        p = np.ascontiguousarray(member_covariance(bstate, i))
        key = bparams.q_value[i].tobytes() + bparams.r_value[i].tobytes() + p.tobytes()
        index[i] = keys.setdefault(key, len(keys))
    rep = np.array([np.flatnonzero(index == g)[0] for g in range(len(keys))], dtype=np.intp)
    covariances = np.stack([member_covariance(bstate, int(i)) for i in rep])
    groups = CovarianceGroups(index, bparams.q_value[rep], bparams.r_value[rep])
    return bstate._replace(P=covariances, groups=groups)
