"""The innovation-driven process noise (sshc.features.adaptive): its statistic, and a Jacobian that
has lost rank."""

from __future__ import annotations

import numpy as np
import pytest

from sshc.controllers.sshc import SSHController, feature_set
from sshc.estimation.defaults import DEFAULT_ADAPTIVE_Q_P_SCALE, default_params
from sshc.estimation.filter import Predicted
from sshc.estimation.kernels.base import Linearisation, Prior
from sshc.estimation.layout import initial_filter_state
from sshc.estimation.plan import FilterPlan, filter_plan
from sshc.features.adaptive import AdaptiveProcessNoise, AdaptiveState, manifold_steps
from sshc.features.base import Step
from sshc.synergy.base import Box, SynergyMap
from sshc.synergy.limited import JointLimitedSynergy
from sshc.synergy.linear import LinearSynergy, paper_synergy


def _limited_map() -> JointLimitedSynergy:
    """A map whose second dimension drives joint 2 alone, which stops at 1.6 (p2 > 0.6)."""
    base = LinearSynergy(
        np.array([0.0, 0.0, 1.0]),
        np.array([[1.0, 0.0], [0.5, 0.0], [0.0, 1.0]]),
        Box(np.array([0.0, 0.0]), np.array([1.0, 1.0])),
        Box(np.array([-2.0, -2.0, -2.0]), np.array([2.0, 2.0, 1.6])),
    )
    return JointLimitedSynergy(base)


def _step(plan: FilterPlan, p: np.ndarray, feedback: np.ndarray) -> Step:
    """One member at ``p`` (M,) as the hooks see it, predicted to stay there: the feedback
    innovation is ``feedback - G(p)``."""
    state = initial_filter_state(plan, p[None])
    step = Step(plan, state, feedback[None], np.zeros((1, plan.n_controls)))
    linearisation = None
    if plan.affine is None:
        g: SynergyMap = plan.synergy
        linearisation = Linearisation(
            np.asarray(g.evaluate_batch(p[None]), dtype=np.float64),
            np.asarray(g.jacobian_batch(p[None]), dtype=np.float64),
        )
    window = np.zeros((1, plan.n_slots * plan.n_controls))
    step.predicted = Predicted(
        state, Prior(state.x, state.P), window, None, linearisation, np.zeros(1, dtype=bool), None
    )
    return step


def _monitor_and_scale(
    settings: AdaptiveProcessNoise, plan: FilterPlan, state: AdaptiveState, p: np.ndarray, e: np.ndarray
) -> tuple[AdaptiveState, float]:
    """Move the monitor on by the innovation ``e`` at ``p``; the next prediction's ``Q_p`` factor."""
    g: SynergyMap = plan.synergy
    state = settings.after(state, _step(plan, p, g(p) + e))
    scale = settings.noise(state, _step(plan, p, g(p)))
    return state, float(scale[0])


def test_manifold_steps_are_the_weighted_least_squares_steps() -> None:
    rng = np.random.default_rng(0)
    jac = rng.normal(size=(3, 5, 2))
    r_f = np.stack([np.diag(rng.uniform(0.1, 1.0, size=5)) for _ in range(3)])
    e = rng.normal(size=(3, 5))
    r_inv_j = np.linalg.solve(r_f, jac)
    info = np.swapaxes(jac, 1, 2) @ r_inv_j
    got = manifold_steps(r_inv_j, info, e)
    for b in range(3):
        w = np.linalg.cholesky(np.linalg.inv(r_f[b]))  # test oracle only: whiten and solve by lstsq
        expected, *_ = np.linalg.lstsq(w.T @ jac[b], w.T @ e[b], rcond=None)
        np.testing.assert_allclose(got[b], expected, atol=1e-12)


def test_rank_deficient_jacobian_gives_the_minimum_norm_step() -> None:
    # Control dimension 2 moves no joint (every joint it drives is at its limit): the step must
    # put nothing there and explain the innovation with dimension 1 alone.
    jac = np.array([[[1.0, 0.0], [1.0, 0.0], [-1.0, 0.0]]])
    e = np.array([[0.3, 0.3, -0.3]])
    r_inv_j = jac / 0.3
    step = manifold_steps(r_inv_j, np.swapaxes(jac, 1, 2) @ r_inv_j, e)
    np.testing.assert_allclose(step, [[0.3, 0.0]], atol=1e-12)
    # The same through the feature's hooks, where the limited map's Jacobian has lost rank.
    settings = AdaptiveProcessNoise()
    g = _limited_map()
    plan = filter_plan(default_params(g, feedback_variance=0.3))
    p = np.array([0.2, 0.9])
    assert np.linalg.matrix_rank(g.jacobian(p)) == 1
    state = settings.start(plan, p[None])
    state, scale = _monitor_and_scale(settings, plan, state, p, np.array([0.3, 0.3, -0.3]))
    assert np.all(np.isfinite(state.monitor)) and state.monitor[0, 1] == 0.0
    assert np.isfinite(scale) and scale >= 1.0


def test_noise_alone_rarely_scales_and_a_persistent_offset_does() -> None:
    settings = AdaptiveProcessNoise()
    plan = filter_plan(default_params(paper_synergy(), feedback_variance=0.3))
    p = np.array([0.5, -0.3])
    state = settings.start(plan, p[None])
    rng = np.random.default_rng(1)
    scaled = 0
    for _ in range(5000):
        state, scale = _monitor_and_scale(settings, plan, state, p, rng.normal(0, np.sqrt(0.3), 3))
        scaled += scale > 1.0
    # The threshold is the chi-square quantile for 10 % false alarms; the moving average's samples
    # are correlated, so allow a factor 2 around it.
    assert 0.05 < scaled / 5000 < 0.2
    for _ in range(100):
        state, scale = _monitor_and_scale(settings, plan, state, p, np.array([0.5, 0.5, -0.5]))
    assert scale > 100.0


def test_settings_are_checked_by_name() -> None:
    for kwargs, message in [
        ({"time_constant": 0.0}, "time_constant"),
        ({"false_alarm": 1.0}, "false_alarm"),
        ({"gain": -1.0}, "gain"),
        ({"max_scale": 0.5}, "max_scale"),
    ]:
        with pytest.raises(ValueError, match=message):
            AdaptiveProcessNoise(**kwargs)


def test_adaptive_controller_runs_where_joint_limits_remove_a_direction() -> None:
    # A map whose second dimension drives one joint only; commanding it on drives that joint to
    # its limit within 0.5 s, after which J^T R^-1 J is singular, and the controller must go on.
    g = _limited_map()
    params = default_params(g, feedback_variance=0.01, q_p_scale=DEFAULT_ADAPTIVE_Q_P_SCALE)
    ctl = SSHController(params, features=(AdaptiveProcessNoise(),))
    rng = np.random.default_rng(2)
    ctl.reset(np.array([0.2, 0.5]))
    singular = 0
    for _ in range(200):
        q = np.clip(g(ctl.position), -2, 1.6) + rng.normal(0, 0.1, 3)
        out = ctl.step(q, np.array([0.1, 0.2]))
        assert np.all(np.isfinite(out))
        jac = g.jacobian(ctl.state.x[0, :2])
        singular += int(np.linalg.matrix_rank(jac) < 2)
    assert singular > 100  # the rank-deficient case was really exercised
    assert np.all(np.isfinite(ctl.feature_state("adaptive_noise").monitor))


def test_a_persistent_offset_raises_the_controllers_q_p_and_a_blackout_turns_it_off() -> None:
    # With fault handling: a persistent offset of the feedback along the manifold (W @ [-0.5, 0])
    # scales Q_p up in the predictions until the estimate has moved there, then the scale falls
    # back to 1. While no feedback arrives the position noise is off (fault handling's factor 0
    # times the adaptive one) and the monitor, which sees no innovation, stays finite.
    g = paper_synergy()
    params = default_params(g, feedback_variance=0.3, q_p_scale=DEFAULT_ADAPTIVE_Q_P_SCALE)
    ctl = SSHController(params, features=feature_set(stall=False, rest=False, adaptive=True))
    assert ctl.feature_names == ("fault_handling", "adaptive_noise")
    start = np.array([0.5, -0.3])
    ctl.reset(start)
    scales = []
    for _ in range(100):
        ctl.step(g(start) + np.array([0.5, 0.5, -0.5]), np.zeros(2))
        assert ctl.batch.last_step is not None and ctl.batch.last_step.q_scale is not None
        scales.append(float(ctl.batch.last_step.q_scale[0]))
    assert max(scales) > 100.0 and scales[-1] == 1.0
    np.testing.assert_allclose(ctl.position, [0.0, -0.3], atol=0.02)
    p_before = ctl.state.P[0, :2, :2].copy()
    for _ in range(5):
        ctl.step(None, np.zeros(2))
        assert ctl.batch.last_step is not None and ctl.batch.last_step.q_scale is not None
        assert ctl.batch.last_step.q_scale[0] == 0.0
    assert np.all(np.isfinite(ctl.feature_state("adaptive_noise").monitor))
    # No feedback and no position noise: the position covariance does not grow with the blackout.
    assert np.trace(ctl.state.P[0, :2, :2]) <= np.trace(p_before) * 1.01
