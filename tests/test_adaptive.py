"""The innovation-driven process noise: its statistic, and a Jacobian that has lost rank."""

from __future__ import annotations

import numpy as np
from scipy.linalg import cho_factor

from sshc.controllers.sshc import SSHController
from sshc.estimation.adaptive import AdaptiveProcessNoise, manifold_step, next_monitor, noise_scale
from sshc.estimation.defaults import default_params
from sshc.synergy.base import Box
from sshc.synergy.limited import JointLimitedSynergy
from sshc.synergy.linear import LinearSynergy, paper_synergy


def _r_f_cho(n: int, variance: float) -> tuple[np.ndarray, bool]:
    return cho_factor(np.eye(n) * variance, lower=True)


def test_manifold_step_is_the_weighted_least_squares_step() -> None:
    rng = np.random.default_rng(0)
    jac = rng.normal(size=(5, 2))
    r_f = np.diag(rng.uniform(0.1, 1.0, size=5))
    e = rng.normal(size=5)
    w = np.linalg.cholesky(np.linalg.inv(r_f))  # test oracle only: whiten and solve by lstsq
    expected, *_ = np.linalg.lstsq(w.T @ jac, w.T @ e, rcond=None)
    got = manifold_step(jac, e, cho_factor(r_f, lower=True))
    np.testing.assert_allclose(got, expected, atol=1e-12)


def test_rank_deficient_jacobian_gives_the_minimum_norm_step() -> None:
    # Control dimension 2 moves no joint (every joint it drives is at its limit): the step must
    # put nothing there and explain the innovation with dimension 1 alone.
    jac = np.array([[1.0, 0.0], [1.0, 0.0], [-1.0, 0.0]])
    e = np.array([0.3, 0.3, -0.3])
    step = manifold_step(jac, e, _r_f_cho(3, 0.3))
    np.testing.assert_allclose(step, [0.3, 0.0], atol=1e-12)
    monitor = next_monitor(AdaptiveProcessNoise(), 0.02, np.zeros(2), jac, e, _r_f_cho(3, 0.3))
    assert np.all(np.isfinite(monitor)) and monitor[1] == 0.0
    scale = noise_scale(AdaptiveProcessNoise(), 0.02, monitor, jac, _r_f_cho(3, 0.3))
    assert np.isfinite(scale) and scale >= 1.0


def test_noise_alone_rarely_scales_and_a_persistent_offset_does() -> None:
    settings = AdaptiveProcessNoise()
    jac = paper_synergy().jacobian(np.array([0.5, -0.3]))
    assert jac is not None
    cho = _r_f_cho(3, 0.3)
    rng = np.random.default_rng(1)
    monitor, scaled = np.zeros(2), 0
    for _ in range(5000):
        monitor = next_monitor(settings, 0.02, monitor, jac, rng.normal(0, np.sqrt(0.3), 3), cho)
        scaled += noise_scale(settings, 0.02, monitor, jac, cho) > 1.0
    # The threshold is the chi-square quantile for 10 % false alarms; the moving average's samples
    # are correlated, so allow a factor 2 around it.
    assert 0.05 < scaled / 5000 < 0.2
    for _ in range(100):
        monitor = next_monitor(settings, 0.02, monitor, jac, np.array([0.5, 0.5, -0.5]), cho)
    assert noise_scale(settings, 0.02, monitor, jac, cho) > 100.0


def test_adaptive_controller_runs_where_joint_limits_remove_a_direction() -> None:
    # A map whose second dimension drives one joint only; commanding it on drives that joint to
    # its limit within 0.5 s, after which J^T R^-1 J is singular, and the controller must go on.
    base = LinearSynergy(
        np.array([0.0, 0.0, 1.0]),
        np.array([[1.0, 0.0], [0.5, 0.0], [0.0, 1.0]]),
        Box([0.0, 0.0], [1.0, 1.0]),
        Box([-2.0, -2.0, -2.0], [2.0, 2.0, 1.6]),
    )
    g = JointLimitedSynergy(base)
    ctl = SSHController(default_params(g, feedback_variance=0.01, adaptive=AdaptiveProcessNoise()))
    rng = np.random.default_rng(2)
    ctl.reset(np.array([0.2, 0.5]))
    singular = 0
    for _ in range(200):
        q = np.clip(g(ctl.position), -2, 1.6) + rng.normal(0, 0.1, 3)
        out = ctl.step(q, np.array([0.1, 0.2]))
        assert np.all(np.isfinite(out))
        jac = g.jacobian(ctl.state.belief.x[:2])
        assert jac is not None
        singular += int(np.linalg.matrix_rank(jac) < 2)
    assert singular > 100  # the rank-deficient case was really exercised
