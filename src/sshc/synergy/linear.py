"""Linear synergy maps ``q = q0 + W p`` (PCA eigengrasps) and the paper's three-finger map."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike

from sshc._validate import FloatArray, as_matrix, as_vector
from sshc.synergy.base import Box, SynergyMap

__all__ = ["PAPER_FINGERS", "PAPER_OPEN_HAND", "LinearSynergy", "paper_synergy"]

#: Joint order of the paper's simulated hand (Section II-B).
PAPER_FINGERS: tuple[str, ...] = ("middle", "index", "thumb")
#: The open hand: middle and index up at 1, thumb down at -1.
PAPER_OPEN_HAND: tuple[float, float, float] = (1.0, 1.0, -1.0)


class LinearSynergy(SynergyMap):
    """``G(p) = q0 + W p`` with an analytic Jacobian ``W``.

    Parameters
    ----------
    origin : array_like, shape (N,)
        ``q0``, the posture at ``p = 0``.
    weights : array_like, shape (N, M)
        ``W``; column i is the joint-space direction of control dimension i.
    control_box : Box
        Bounds of p.
    joint_limits : Box
        Joint limits.
    joint_names : sequence of str, optional
        N names; defaults to ``q0 .. q{N-1}``.
    """

    def __init__(
        self,
        origin: ArrayLike,
        weights: ArrayLike,
        control_box: Box,
        joint_limits: Box,
        joint_names: Sequence[str] | None = None,
    ) -> None:
        q0 = as_vector("origin", origin)
        n = q0.shape[0]
        w_arr = np.asarray(weights, dtype=np.float64)
        if w_arr.ndim != 2:
            raise ValueError(f"weights: expected an (N, M) matrix, got shape {w_arr.shape}")
        w = as_matrix("weights", w_arr, (n, w_arr.shape[1]))
        m = w.shape[1]
        if m < 1:
            raise ValueError("weights: needs at least one column (M >= 1)")
        if control_box.dim != m:
            raise ValueError(f"control_box: has {control_box.dim} coordinates, weights has M={m} columns")
        if joint_limits.dim != n:
            raise ValueError(f"joint_limits: has {joint_limits.dim} coordinates, origin has N={n} joints")
        names = tuple(joint_names) if joint_names is not None else tuple(f"q{i}" for i in range(n))
        if len(names) != n:
            raise ValueError(f"joint_names: expected {n} names, got {len(names)}")
        q0.flags.writeable = False
        w.flags.writeable = False
        self._origin = q0
        self._weights = w
        self._control_box = control_box
        self._joint_limits = joint_limits
        self.joint_names = names

    @property
    def n_controls(self) -> int:
        return int(self._weights.shape[1])

    @property
    def n_joints(self) -> int:
        return int(self._weights.shape[0])

    @property
    def control_box(self) -> Box:
        return self._control_box

    @property
    def joint_limits(self) -> Box:
        return self._joint_limits

    @property
    def origin(self) -> FloatArray:
        """``q0``, shape ``(N,)`` (read-only)."""
        return self._origin

    @property
    def weights(self) -> FloatArray:
        """``W``, shape ``(N, M)`` (read-only)."""
        return self._weights

    def __call__(self, p: FloatArray) -> FloatArray:
        return self._origin + self._weights @ p

    def affine(self) -> tuple[FloatArray, FloatArray]:
        return self._origin, self._weights

    def jacobian(self, p: FloatArray) -> FloatArray:
        return self._weights

    def jacobian_batch(self, p: FloatArray) -> FloatArray:
        return np.broadcast_to(self._weights, (p.shape[0], *self._weights.shape))

    def evaluate_batch(self, p: FloatArray) -> FloatArray:
        return self._origin + p @ self._weights.T

    def pseudo_inverse(self, q: FloatArray) -> FloatArray:
        """Least-squares ``p`` with ``G(p)`` closest to ``q`` (shape ``(N,)`` to ``(M,)``)."""
        sol, *_ = np.linalg.lstsq(self._weights, q - self._origin, rcond=None)
        return np.asarray(sol, dtype=np.float64)

    def __repr__(self) -> str:
        return f"LinearSynergy(M={self.n_controls}, N={self.n_joints})"


def paper_synergy() -> LinearSynergy:
    """The paper's two-dimensional control space for the three-finger hand (Section II-B 2).

    Joint order ``(middle, index, thumb)``, each finger in ``[-1, 1]``; the open hand is
    ``(1, 1, -1)`` and closing moves every finger toward 0.

    - Dimension 1 closes all three fingers together: at ``p1 = 1`` all three are at 0, so a
      positive ``v_c1`` alone closes the grip on an object.
    - Dimension 2 flexes the middle finger alone (toward 0), so a negative ``v_c2`` keeps the
      middle finger away from the index to form a pinch.

    ``G(p) = (1 - p1 - p2, 1 - p1, -1 + p1)``; control-space box ``p1 in [0, 1]`` (open to
    closed) and ``p2 in [-1, 0]`` (middle finger held back from the others by up to 1, down to
    moving with them). Both boxes put the open hand at a corner (``p = 0``), so opening "until the
    hand is open" brings every controller that respects the box to the same point.
    """
    weights = np.array([[-1.0, -1.0], [-1.0, 0.0], [1.0, 0.0]])
    return LinearSynergy(
        origin=np.array(PAPER_OPEN_HAND),
        weights=weights,
        control_box=Box(np.array([0.0, -1.0]), np.array([1.0, 0.0])),
        joint_limits=Box.uniform(3, -1.0, 1.0),
        joint_names=PAPER_FINGERS,
    )
