"""Least-squares inverse of a synergy map, used only by the inverse-feedback baseline (Eq. 3)."""

from __future__ import annotations

import numpy as np

from sshc._validate import FloatArray
from sshc.synergy.base import SynergyMap, forward_difference_jacobian
from sshc.synergy.linear import LinearSynergy

__all__ = ["least_squares_inverse"]


def least_squares_inverse(
    g: SynergyMap,
    q: FloatArray,
    initial: FloatArray,
    *,
    iterations: int = 10,
    tolerance: float = 1e-10,
) -> FloatArray:
    """The control-space point ``p`` (M,) whose ``G(p)`` is closest to ``q`` (N,) in least squares.

    A :class:`LinearSynergy` is inverted exactly with its pseudo-inverse. Any other map is
    inverted by Gauss-Newton from ``initial``, using the analytic Jacobian if the map has one.
    """
    if isinstance(g, LinearSynergy):
        return g.pseudo_inverse(q)
    p = np.array(initial, dtype=np.float64)
    for _ in range(iterations):
        g_p = np.asarray(g(p), dtype=np.float64)
        jac = g.jacobian(p)
        if jac is None:
            jac = forward_difference_jacobian(g, p, g_p)
        delta, *_ = np.linalg.lstsq(jac, q - g_p, rcond=None)
        p = p + delta
        if float(np.max(np.abs(delta))) < tolerance:
            break
    return p
