"""The Pareto front of settings points over several measures, each to be minimised or maximised."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

__all__ = ["pareto_front"]


def pareto_front(values: Sequence[Sequence[float]], higher: Sequence[bool]) -> list[int]:
    """Indices (ascending) of the points no other point dominates.

    Point ``j`` dominates ``i`` when it is at least as good on every measure and better on one;
    ``higher[k]`` says whether a larger value of measure ``k`` is better. Equal points do not
    dominate each other (both stay). Values may be infinite (an event that never happened is
    worst); NaN is an error.

    Parameters
    ----------
    values : array_like, shape (P, K)
        ``values[i][k]``: measure ``k`` of point ``i``.
    higher : sequence of bool, length K
    """
    if len(values) == 0:
        return []
    v = np.asarray(values, dtype=np.float64)
    if v.ndim != 2 or v.shape[1] != len(higher):
        raise ValueError(f"values: expected shape (P, {len(higher)}), got {v.shape}")
    if np.isnan(v).any():
        raise ValueError("values: NaN (give an event that never happened as the worst value, inf)")
    cost = np.where(np.asarray(higher, dtype=bool), -v, v)
    keep = []
    for i in range(cost.shape[0]):
        no_worse = np.all(cost <= cost[i], axis=1)
        better = np.any(cost < cost[i], axis=1)
        if not np.any(no_worse & better):
            keep.append(i)
    return keep
