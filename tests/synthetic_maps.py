"""Synthetic synergy maps for tests."""

from __future__ import annotations

import numpy as np

from sshc.synergy.base import Box, SynergyMap

__all__ = [
    "AnalyticHalfTanhSynergy",
    "HalfTanhSynergy",
    "TanhSynergy",
    "VectorisedAnalyticHalfTanhSynergy",
    "VectorisedHalfTanhSynergy",
    "random_spd",
]


class TanhSynergy(SynergyMap):
    """A smooth nonlinear test map ``q = q0 + W tanh(p)`` with an analytic Jacobian."""

    def __init__(self, n_joints: int, n_controls: int, seed: int, analytic: bool = True) -> None:
        rng = np.random.default_rng(seed)
        self.q0 = rng.normal(size=n_joints)
        self.w = rng.normal(size=(n_joints, n_controls))
        self.analytic = analytic
        self.joint_names = tuple(f"j{i}" for i in range(n_joints))

    @property
    def n_controls(self) -> int:
        return int(self.w.shape[1])

    @property
    def n_joints(self) -> int:
        return int(self.w.shape[0])

    @property
    def control_box(self) -> Box:
        return Box.uniform(self.n_controls, -2.0, 2.0)

    @property
    def joint_limits(self) -> Box:
        return Box.uniform(self.n_joints, -10.0, 10.0)

    def __call__(self, p: np.ndarray) -> np.ndarray:
        return self.q0 + self.w @ np.tanh(p)

    def jacobian(self, p: np.ndarray) -> np.ndarray:
        if not self.analytic:
            return super().jacobian(p)  # forward differences
        return self.w * (1.0 - np.tanh(p) ** 2)


class HalfTanhSynergy(SynergyMap):
    """``q = q0 + W tanh(p / 2)`` for given ``q0`` (N,) and ``W`` (N, M), without an analytic
    Jacobian (forward differences); box [-2, 2]^M, joint limits [-1.5, 1.5]^N."""

    def __init__(self, origin: np.ndarray, weights: np.ndarray) -> None:
        self._origin, self._weights = origin, weights
        self.joint_names = tuple(f"q{i}" for i in range(origin.shape[0]))

    @property
    def n_controls(self) -> int:
        return int(self._weights.shape[1])

    @property
    def n_joints(self) -> int:
        return int(self._weights.shape[0])

    @property
    def control_box(self) -> Box:
        return Box.uniform(self.n_controls, -2.0, 2.0)

    @property
    def joint_limits(self) -> Box:
        return Box.uniform(self.n_joints, -1.5, 1.5)

    def __call__(self, p: np.ndarray) -> np.ndarray:
        return self._origin + self._weights @ np.tanh(0.5 * p)


class VectorisedHalfTanhSynergy(HalfTanhSynergy):
    """The same map with a vectorised batch evaluation (rounds differently from ``__call__``)."""

    def evaluate_batch(self, p: np.ndarray) -> np.ndarray:
        return self._origin + np.tanh(0.5 * p) @ self._weights.T


class AnalyticHalfTanhSynergy(HalfTanhSynergy):
    """The same map with its analytic Jacobian ``W diag(1 - tanh(p / 2)^2) / 2``."""

    def jacobian(self, p: np.ndarray) -> np.ndarray:
        return self._weights * (0.5 * (1.0 - np.tanh(0.5 * p) ** 2))[None, :]


class VectorisedAnalyticHalfTanhSynergy(VectorisedHalfTanhSynergy, AnalyticHalfTanhSynergy):
    """Both: a vectorised batch evaluation and the analytic Jacobian."""


def random_spd(rng: np.random.Generator, size: int, scale: float) -> np.ndarray:
    """A random well-conditioned SPD matrix with entries of order ``scale``."""
    a = rng.normal(size=(size, size))
    return scale * (a @ a.T / size + np.eye(size))
