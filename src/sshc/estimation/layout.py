"""The state of B SSHC filters, and how their covariances are laid out.

One shape convention for the whole filter: B members on a leading axis (a single controller is a
batch of one), G covariance groups. Member ``b`` has mean ``x[b]`` and covariance ``P[group[b]]``;
group ``g`` uses parameter set ``group_param[g]`` of the plan (:mod:`sshc.estimation.plan`).

* **Per-member layout** (``G = B``): every member its own covariance. Needed when the covariance
  depends on the member's data (a nonlinear map's Jacobian, adaptive noise, a member's own
  missing sensors).
* **Shared layout** (``G < B``): members whose covariance recursion is identical share one: the
  Monte Carlo trials of one controller on an affine map with fixed noise, whose covariance does
  not depend on the data. Sharing is only a layout: every member's result is the one it would have
  alone.

A step keeps the layout as long as the members of a group see the same model (same masks and
noise scaling); :func:`split_groups` gives each distinct model its own group when they do not.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from sshc._validate import FloatArray
from sshc.estimation.plan import FilterPlan, IndexArray

__all__ = ["FilterState", "expand", "initial_filter_state", "member_covariance", "split_groups"]


class FilterState(NamedTuple):
    """B filters after a step.

    Attributes
    ----------
    x : ndarray, shape (B, n)
        Posterior means.
    P : ndarray, shape (G, n, n)
        Posterior covariances, one per group.
    commands : ndarray, shape (B, L, M)
        Command windows, oldest first (NaN marks a missing command).
    group : ndarray of intp, shape (B,)
        Each member's covariance group.
    group_param : ndarray of intp, shape (G,)
        Each group's parameter set in the plan.
    """

    x: FloatArray
    P: FloatArray
    commands: FloatArray
    group: IndexArray
    group_param: IndexArray

    @property
    def size(self) -> int:
        """B."""
        return int(self.x.shape[0])

    @property
    def shared(self) -> bool:
        """True when fewer covariances than members are carried."""
        return int(self.P.shape[0]) < int(self.x.shape[0])


def initial_filter_state(
    plan: FilterPlan,
    positions: FloatArray,
    *,
    member_params: IndexArray | None = None,
    position_variance: float = 1e-4,
    velocity_variance: float = 1e-4,
    share: bool = True,
) -> FilterState:
    """B filters at rest at ``positions`` ``(B, M)`` with a diagonal covariance.

    ``member_params`` ``(B,)`` picks each member's parameter set (default: set 0 for all). With
    ``share``, members of one parameter set share one covariance (they start equal); they stay
    shared as long as the model allows.
    """
    b, m, n = positions.shape[0], plan.n_controls, plan.n_state
    params = np.zeros(b, dtype=np.intp) if member_params is None else np.asarray(member_params, dtype=np.intp)
    if params.shape != (b,) or np.any(params < 0) or np.any(params >= plan.size):
        raise ValueError(f"member_params: expected {b} indices in 0..{plan.size - 1}")
    x = np.zeros((b, n))
    x[:, :m] = positions
    diag = np.concatenate([np.full(m, position_variance), np.full(n - m, velocity_variance)])
    if share:
        group_param, group = np.unique(params, return_inverse=True)
    else:
        group_param, group = params.copy(), np.arange(b)
    p = np.zeros((group_param.shape[0], n, n))
    p[:, np.arange(n), np.arange(n)] = diag
    return FilterState(
        x, p, np.zeros((b, plan.n_slots, m)), group.astype(np.intp), group_param.astype(np.intp)
    )


def member_covariance(state: FilterState, index: int) -> FloatArray:
    """The covariance of member ``index`` (a view)."""
    return state.P[int(state.group[index])]


def expand(state: FilterState) -> FilterState:
    """The same state in the per-member layout (``G = B``, member ``b`` in group ``b``)."""
    if not state.shared and np.array_equal(state.group, np.arange(state.size)):
        return state
    return state._replace(
        P=state.P[state.group], group=np.arange(state.size), group_param=state.group_param[state.group]
    )


def split_groups(state: FilterState, keys: list[bytes] | None) -> FilterState:
    """Give members of a group their own groups where their step ``keys`` (one per member) differ.

    ``None`` keys (every member sees the same model) keep the layout as it is.
    """
    if keys is None or state.P.shape[0] == state.size:
        return state
    seen: dict[tuple[int, bytes], int] = {}
    group = np.empty(state.size, dtype=np.intp)
    for b, key in enumerate(keys):
        group[b] = seen.setdefault((int(state.group[b]), key), len(seen))
    if len(seen) == state.P.shape[0]:
        return state
    source = np.array([g for g, _ in seen], dtype=np.intp)
    return state._replace(P=state.P[source], group=group, group_param=state.group_param[source])
