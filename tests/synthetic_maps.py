"""Synthetic synergy maps for tests."""

from __future__ import annotations

import numpy as np

from sshc.synergy.base import Box, SynergyMap

__all__ = ["TanhSynergy"]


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

    def jacobian(self, p: np.ndarray) -> np.ndarray | None:
        return self.w * (1.0 - np.tanh(p) ** 2) if self.analytic else None
