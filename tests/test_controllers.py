"""The two baselines (Eq. 2 and Eq. 3) and the shared controller contract."""

from __future__ import annotations

import numpy as np
import pytest

from sshc.controllers.base import Controller
from sshc.controllers.integrator import IntegratorController
from sshc.controllers.inverse_feedback import InverseFeedbackController
from sshc.controllers.sshc import SSHController
from sshc.estimation.defaults import default_params, joint_isotropic_position_noise
from sshc.synergy.inverse import least_squares_inverse
from sshc.synergy.linear import paper_synergy
from synthetic_maps import TanhSynergy


def test_all_controllers_meet_the_contract() -> None:
    g = paper_synergy()
    for ctl in (
        SSHController(default_params(g, feedback_variance=0.3)),
        IntegratorController(g),
        InverseFeedbackController(g),
    ):
        assert isinstance(ctl, Controller)
        ctl.reset(np.array([0.5, 0.0]))
        out = ctl.step(g(np.array([0.5, 0.0])), np.zeros(2))
        assert out.shape == (3,) and out.dtype == np.float64
        assert ctl.position.shape == (2,)


def test_integrator_integrates_and_clips_to_the_box() -> None:
    g = paper_synergy()
    ctl = IntegratorController(g, dt=0.02)
    ctl.reset()
    for _ in range(10):
        ctl.step(np.zeros(3), np.array([1.0, -1.0]))
    np.testing.assert_allclose(ctl.position, [0.2, -0.2])
    for _ in range(100):
        ctl.step(np.zeros(3), np.array([1.0, -1.0]))
    np.testing.assert_allclose(ctl.position, [1.0, -1.0])  # the box is p1 in [0, 1], p2 in [-1, 1]


def test_inverse_feedback_follows_feedback_through_the_pseudo_inverse() -> None:
    g = paper_synergy()
    ctl = InverseFeedbackController(g, cutoff_hz=1e3, lead_steps=1)  # cutoff far above Nyquist: alpha ~ 1
    ctl.reset()
    target = np.array([0.4, -0.3])
    off_manifold = g(target) + np.array([0.0, 0.1, 0.1])  # (0, 1, 1) is normal to the manifold
    ctl.step(off_manifold, np.zeros(2))
    np.testing.assert_allclose(ctl.position, target, atol=1e-9)


def test_gauss_newton_inverse_recovers_a_nonlinear_point() -> None:
    g = TanhSynergy(5, 2, seed=11)
    p = np.array([0.4, -0.8])
    np.testing.assert_allclose(least_squares_inverse(g, g(p), np.zeros(2)), p, atol=1e-8)


def test_joint_isotropic_position_noise_is_inverse_gram() -> None:
    g = paper_synergy()
    q = joint_isotropic_position_noise(g, 2.0)
    np.testing.assert_allclose(q @ (g.weights.T @ g.weights), 2.0 * np.eye(2), atol=1e-12)


@pytest.mark.parametrize("cls", [IntegratorController, InverseFeedbackController])
def test_baselines_reject_malformed_inputs(cls: type) -> None:
    ctl = cls(paper_synergy())
    with pytest.raises(ValueError, match="command: expected length 2"):
        ctl.step(np.zeros(3), np.zeros(3))
