"""Least-squares inverse of a synergy map, used only by the inverse-feedback baseline (Eq. 3)."""

from __future__ import annotations

import numpy as np

from sshc._validate import FloatArray
from sshc.synergy.base import SynergyMap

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

    An affine map (:meth:`~sshc.synergy.base.SynergyMap.affine`) is inverted exactly in least
    squares. Any other map is inverted by Gauss-Newton from ``initial`` with its Jacobian.
    """
    affine = g.affine()
    if affine is not None:
        sol, *_ = np.linalg.lstsq(affine[1], q - affine[0], rcond=None)
        return np.asarray(sol, dtype=np.float64)
    p = np.array(initial, dtype=np.float64)
    for _ in range(iterations):
        g_p = np.asarray(g(p), dtype=np.float64)
        jac = np.asarray(g.jacobian(p), dtype=np.float64)
        delta, *_ = np.linalg.lstsq(jac, q - g_p, rcond=None)
        p = p + delta
        if float(np.max(np.abs(delta))) < tolerance:
            break
    return p
