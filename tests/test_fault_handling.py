"""Fault handling (sshc.features.faults): input screening, watchdog, guarded output, the masked
update it relies on, what happens when an update fails, and a property test.

The long-run check (3 x 10^5 steps in the suite, 10^6 with ``SSHC_LONG_RUN_STEPS=1000000``) runs
the pure covariance recursion of the masked step (prediction, then the
Joseph-form update on the surviving rows), which for a linear G does not depend on the data, only
on which rows survive. It runs four filters (two stacks on two processes), with row masks drawn
from the fault scenarios' processes; the first steps are checked against the kernels themselves.
"""

from __future__ import annotations

import multiprocessing
import os
import time
from concurrent.futures import ProcessPoolExecutor
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from sshc.controllers.base import Controller
from sshc.controllers.sshc import BatchedSSHC, SSHController, default_features, feature_set
from sshc.estimation.defaults import DEFAULT_ADAPTIVE_Q_P_SCALE, DEFAULT_Q_P_SCALE, default_params
from sshc.estimation.ekf import GaussianState, condition_on, initial_state, measurement_model
from sshc.estimation.kernels import get_kernel
from sshc.estimation.kernels.base import Measurement, Posterior, Prior
from sshc.estimation.layout import FilterState, initial_filter_state
from sshc.estimation.model import SSHCParams
from sshc.estimation.plan import FilterPlan, filter_plan
from sshc.features.adaptive import AdaptiveProcessNoise
from sshc.features.base import Feature
from sshc.features.faults import FaultHandling, FaultState
from sshc.plants.kinematic import paper_hand
from sshc.scenarios import paper
from sshc.scenarios.faults import NaNRegion, NaNRegionSynergy
from sshc.scenarios.simulate import simulate
from sshc.synergy.linear import paper_synergy

G = paper_synergy()
LOWER, UPPER = G.joint_limits.lower, G.joint_limits.upper
KERNELS = ("structured", "reference")


def _in_limits(q: np.ndarray) -> bool:
    return q.shape == (3,) and bool(np.all(np.isfinite(q)) and np.all(q >= LOWER) and np.all(q <= UPPER))


def _faults_only(params: SSHCParams, faults: FaultHandling | None = None, **kwargs: Any) -> SSHController:
    """The filter with fault handling alone."""
    handling = FaultHandling() if faults is None else faults
    return SSHController(params, features=feature_set(faults=handling, stall=False, rest=False), **kwargs)


def _faults(ctl: SSHController) -> FaultState:
    state: FaultState = ctl.feature_state("fault_handling")
    return state


def _unused(ctl: SSHController) -> tuple[int, ...]:
    """The feedback rows the last update left out."""
    last = ctl.batch.last_step
    assert last is not None and last.feedback_used is not None
    return tuple(int(i) for i in np.flatnonzero(~last.feedback_used[0]))


# -- the controller --------------------------------------------------------------------------


def test_meets_the_controller_protocol_and_matches_the_plain_filter_on_clean_data(
    paper_params: SSHCParams,
) -> None:
    safe = _faults_only(paper_params)
    assert isinstance(safe, Controller)
    a = simulate(safe, paper_hand(), paper.fig5(), np.random.default_rng(3))
    b = simulate(
        SSHController(paper_params, features=()), paper_hand(), paper.fig5(), np.random.default_rng(3)
    )
    np.testing.assert_allclose(a.joint_command, b.joint_command, rtol=0, atol=1e-12)
    summary = safe.summary()
    assert summary["steps"] == 600 and summary["output_faults"] == 0 and summary["estimator_faults"] == 0


@pytest.mark.parametrize("adaptive", [None, AdaptiveProcessNoise()])
def test_clean_inputs_reproduce_the_plain_step(adaptive: AdaptiveProcessNoise | None) -> None:
    q_p_scale = DEFAULT_Q_P_SCALE if adaptive is None else DEFAULT_ADAPTIVE_Q_P_SCALE
    params = default_params(paper_synergy(), feedback_variance=0.3, q_p_scale=q_p_scale)
    rest: tuple[Feature, ...] = () if adaptive is None else (adaptive,)
    plain = SSHController(params, features=rest)
    safe = SSHController(params, features=feature_set(stall=False, rest=False, adaptive=adaptive or False))
    rng = np.random.default_rng(7)
    for ctl in (plain, safe):
        ctl.reset(np.array([0.3, -0.2]))
    for _ in range(200):
        fb, cmd = paper_synergy()(np.array([0.3, -0.2])) + rng.normal(0, 0.5, 3), rng.normal(0, 0.3, 2)
        plain.step(fb, cmd)
        safe.step(fb, cmd)
    summary = safe.summary()
    assert summary["joints_gated"] == 0 and summary["blocks_gated"] == 0
    np.testing.assert_allclose(safe.state.x, plain.state.x, rtol=0, atol=1e-12)
    np.testing.assert_allclose(safe.state.P, plain.state.P, rtol=0, atol=1e-12)


def test_without_fault_handling_non_finite_inputs_raise_and_change_nothing(paper_params: SSHCParams) -> None:
    ctl = SSHController(paper_params, features=())
    ctl.step(G(np.zeros(2)), np.zeros(2))
    x, p = ctl.state.x.copy(), ctl.state.P.copy()
    for feedback, command in (([np.nan, 1.0, -1.0], [0.0, 0.0]), (G(np.zeros(2)), [np.inf, 0.0])):
        with pytest.raises(ValueError, match="non-finite"):
            ctl.step(feedback, command)
    with pytest.raises(ValueError, match="feedback"):
        ctl.step(None, [0.0, 0.0])
    np.testing.assert_array_equal(ctl.state.x, x)
    np.testing.assert_array_equal(ctl.state.P, p)
    with pytest.raises(ValueError, match="no fault handling"):
        ctl.declare_dead([0])


def test_missing_and_absurd_feedback_are_left_out(paper_params: SSHCParams) -> None:
    ctl = _faults_only(paper_params)
    out = ctl.step([np.nan, 1.0, -1.0], [0.0, 0.0])
    assert _in_limits(out) and _unused(ctl) == (0,)
    ctl.step([1e6, 1.0, -1.0], [0.0, 0.0])
    assert _unused(ctl) == (0,)
    summary = ctl.summary()
    assert summary["feedback_missing"] == 1 and summary["feedback_rejected"] == 1
    ctl.step(None, [0.0, 0.0])
    assert _unused(ctl) == (0, 1, 2)
    last = ctl.batch.last_step
    assert last is not None and last.posterior is not None and last.posterior.feedback_nis[0] == 0.0
    assert ctl.summary()["feedback_missing"] == 4


def test_dead_joints_stay_out_until_declared_alive(paper_params: SSHCParams) -> None:
    ctl = _faults_only(paper_params)
    ctl.declare_dead([1])
    for _ in range(3):
        ctl.step([1.0, 5.0, -1.0], [0.0, 0.0])
        assert 1 in _unused(ctl) and _faults(ctl).alive[0].tolist() == [True, False, True]
    ctl.declare_alive(1)
    ctl.step([1.0, 1.0, -1.0], [0.0, 0.0])
    assert _unused(ctl) == ()
    with pytest.raises(ValueError, match="joints"):
        ctl.declare_dead([3])


def test_bad_commands_are_rejected_counted_and_never_integrated(paper_params: SSHCParams) -> None:
    ctl = _faults_only(paper_params)
    ctl.reset(np.array([0.5, -0.5]))
    before = ctl.position
    for bad in ([np.inf, 0.0], [-np.inf, 0.0], [1e6, 0.0], [0.0, -1e6]):
        ctl.step(G(before), bad)
    assert ctl.summary()["commands_rejected"] == 4
    assert np.linalg.norm(ctl.position - before) < 1e-3
    ctl.step(G(before), [np.nan, 0.0])
    summary = ctl.summary()
    assert summary["commands_missing"] == 1 and summary["commands_rejected"] == 4
    last = ctl.batch.last_step
    assert last is not None and np.isnan(last.command[0, 0]) and last.command[0, 1] == 0.0


def test_watchdog_stops_the_hand_and_a_valid_command_resumes(paper_params: SSHCParams) -> None:
    held = []
    for seed in (0, 1):
        ctl = _faults_only(paper_params, FaultHandling(watchdog_s=0.1))
        ctl.reset(np.array([0.2, -0.2]))
        for _ in range(25):
            ctl.step(G(ctl.position), [0.5, 0.0])
        for _ in range(5):
            ctl.step(G(ctl.position), None)
        last = ctl.batch.last_step
        assert last is not None
        assert _faults(ctl).timed_out[0].tolist() == [True, True] and last.hold[0]
        start = ctl.position
        rng = np.random.default_rng(seed)
        for _ in range(50):
            ctl.step(G(start) + rng.normal(0, 0.5, 3), None)
        # The planned slots settle to zero (a few thousandths); the feedback noise has no say.
        assert np.linalg.norm(ctl.position - start) < 0.005
        held.append(ctl.position)
        assert ctl.summary()["watchdog_trips"] == 2
        ctl.step(G(start), [0.5, 0.0])
        last = ctl.batch.last_step
        assert last is not None
        assert not _faults(ctl).timed_out.any() and not last.hold[0]
    np.testing.assert_array_equal(held[0], held[1])


def test_output_is_held_when_g_fails() -> None:
    g = NaNRegionSynergy(G, NaNRegion((0.35, -np.inf), (0.45, np.inf)))
    ctl = _faults_only(default_params(g, feedback_variance=0.3))
    outputs = [ctl.step(G(ctl.position), [1.0, 0.0]) for _ in range(60)]
    assert all(_in_limits(q) for q in outputs)
    summary = ctl.summary()
    assert summary["output_faults"] > 0 and summary["model_faults"] > 0 and summary["estimator_faults"] == 0
    assert ctl.position[0] > 0.45  # it went on through the region


def test_construction_and_inputs_are_validated(paper_params: SSHCParams) -> None:
    with pytest.raises(ValueError, match="params"):
        SSHController("params")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="FaultHandling"):
        feature_set(faults=1)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="features"):
        SSHController(paper_params, features=(1,))  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="given twice"):
        SSHController(paper_params, features=(FaultHandling(), FaultHandling()))
    for kwargs, message in [
        ({"watchdog_s": 0.0}, "watchdog_s"),
        ({"max_command": np.inf}, "max_command"),
        ({"feedback_margin": -1.0}, "feedback_margin"),
        ({"stuck_samples": 1}, "stuck_samples"),
    ]:
        with pytest.raises(ValueError, match=message):
            FaultHandling(**kwargs)  # type: ignore[arg-type]
    ctl = _faults_only(paper_params)
    with pytest.raises(ValueError, match="feedback: expected length 3, got length 4"):
        ctl.step(np.zeros(4), np.zeros(2))
    with pytest.raises(ValueError, match="command: expected real numbers"):
        ctl.step(np.zeros(3), "fast")


def test_a_stuck_sensor_is_detected_when_enabled(paper_params: SSHCParams) -> None:
    ctl = _faults_only(paper_params, FaultHandling(stuck_samples=5))
    rng = np.random.default_rng(1)
    for _ in range(8):
        ctl.step(np.array([0.7, *rng.normal(0, 0.5, 2)]), [0.0, 0.0])
    assert _unused(ctl) == (0,)
    # Repeated in samples 2-8; from the fifth equal reading on (samples 5-8) it is stuck.
    assert ctl.summary()["stuck_samples"] == 4


def test_the_default_controller_has_fault_handling_first() -> None:
    names = tuple(f.name for f in default_features())
    assert names == ("fault_handling", "stall_restart", "rest_hold")
    ctl = SSHController(default_params(G, feedback_variance=0.3))
    assert ctl.feature_names == names
    out = ctl.step([np.nan, 1.0, -1.0], None)
    assert _in_limits(out) and _unused(ctl) == (0,)


def test_batched_members_are_screened_one_by_one(paper_params: SSHCParams) -> None:
    # Member 1's faults do not touch member 0, which runs as it would alone.
    features = feature_set(stall=False, rest=False)
    batch = BatchedSSHC(paper_params, 2, features=features)
    alone = _faults_only(paper_params)
    rng = np.random.default_rng(2)
    for k in range(60):
        fb = G(np.array([0.2, -0.1])) + rng.normal(0, 0.5, 3)
        cmd = np.array([0.3, -0.1])
        bad_fb = fb.copy()
        bad_fb[k % 3] = np.nan
        bad_cmd = np.array([np.nan, -0.1]) if k % 7 == 0 else cmd
        out = batch.step(np.stack([fb, bad_fb]), np.stack([cmd, bad_cmd]))
        np.testing.assert_allclose(out[0], alone.step(fb, cmd), rtol=0, atol=1e-12)
        assert np.all(np.isfinite(out))
    assert batch.summary()["feedback_missing"] == 60 and batch.summary()["commands_missing"] == 9
    batch.declare_dead([2], members=[0])
    batch.step(np.stack([fb, fb]), np.stack([cmd, cmd]))
    assert batch.last_step is not None and batch.last_step.feedback_used is not None
    assert batch.last_step.feedback_used.tolist() == [[True, True, False], [True, True, True]]


# -- the masked update on the kernels --------------------------------------------------------


def _masked_case(params: SSHCParams, seed: int) -> tuple[FilterPlan, FilterState, Prior, np.ndarray]:
    """A random prior of one member and a measurement ``z = [feedback, window]``."""
    rng = np.random.default_rng(seed)
    plan = filter_plan(params)
    n = plan.n_state
    a = rng.normal(size=(n, n))
    state = initial_filter_state(plan, np.zeros((1, plan.n_controls)))
    x = rng.normal(size=(1, n)) * 0.1
    prior = Prior(x, (a @ a.T * 1e-3 + np.eye(n) * 1e-4)[None])
    state = state._replace(x=x, P=prior.P)
    return plan, state, prior, rng.normal(size=plan.n_meas) * 0.3


def _textbook(
    params: SSHCParams, prior: Prior, z: np.ndarray, valid: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """``x + K (z - h)``, ``P - K H P`` on the rows of ``valid``: the oracle."""
    h, big_h = measurement_model(params, prior.x[0])
    hv, r = big_h[valid], params.R[np.ix_(valid, valid)]
    p = prior.P[0]
    gain = p @ hv.T @ np.linalg.inv(hv @ p @ hv.T + r)
    return prior.x[0] + gain @ (z - h)[valid], p - gain @ hv @ p


@pytest.mark.parametrize("kernel", KERNELS)
def test_all_rows_valid_is_condition_on(paper_params: SSHCParams, kernel: str) -> None:
    plan, state, prior, z = _masked_case(paper_params, 0)
    n_joints = plan.n_joints
    measurement = Measurement(z[None, :n_joints], z[None, n_joints:])
    got = get_kernel(kernel).condition_on(plan, state, prior, measurement, None)
    h, big_h = measurement_model(paper_params, prior.x[0])
    ref = condition_on(paper_params, GaussianState(prior.x[0], prior.P[0]), z - h, big_h)
    np.testing.assert_allclose(got.x[0], ref.x, rtol=0, atol=1e-12)
    np.testing.assert_allclose(got.P[0], ref.P, rtol=0, atol=1e-12)


@pytest.mark.parametrize("kernel", KERNELS)
def test_dropped_rows_match_a_textbook_update_on_the_rest(paper_params: SSHCParams, kernel: str) -> None:
    plan, state, prior, z = _masked_case(paper_params, 1)
    n_joints = plan.n_joints
    valid = np.ones(plan.n_meas, bool)
    valid[[1, 4, 9]] = False  # a feedback row and two command rows
    z_nan = np.where(valid, z, np.nan)  # dropped entries are never read (the kernel gets 0 there)
    measurement = Measurement(
        np.nan_to_num(z_nan[None, :n_joints]),
        np.nan_to_num(z_nan[None, n_joints:]),
        valid[None, :n_joints],
        valid[None, n_joints:],
    )
    got = get_kernel(kernel).condition_on(plan, state, prior, measurement, None)
    x, p = _textbook(paper_params, prior, z, valid)
    np.testing.assert_allclose(got.x[0], x, atol=1e-12)
    np.testing.assert_allclose(got.P[0], p, atol=1e-12)


@pytest.mark.parametrize("kernel", KERNELS)
def test_no_rows_left_is_a_prediction_only(paper_params: SSHCParams, kernel: str) -> None:
    plan, state, prior, z = _masked_case(paper_params, 2)
    n_joints = plan.n_joints
    none = np.zeros(plan.n_meas, bool)
    measurement = Measurement(
        z[None, :n_joints], z[None, n_joints:], none[None, :n_joints], none[None, n_joints:]
    )
    got = get_kernel(kernel).condition_on(plan, state, prior, measurement, None)
    np.testing.assert_array_equal(got.x, prior.x)
    np.testing.assert_array_equal(got.P, prior.P)
    assert got.feedback_nis[0] == 0.0


# -- updates that fail -----------------------------------------------------------------------


class _Broken:
    """The structured kernel, with an update that raises or returns NaN when told to."""

    name = "broken"

    def __init__(self) -> None:
        self.inner = get_kernel("structured")
        self.supports = self.inner.supports
        self.mode: str | None = None

    def predict(self, plan: FilterPlan, state: FilterState, q_scale: np.ndarray | None) -> Prior:
        return self.inner.predict(plan, state, q_scale)

    def condition_on(self, plan: FilterPlan, state: FilterState, prior: Prior, *args: Any) -> Posterior:
        if self.mode == "raise":
            raise np.linalg.LinAlgError("S is not positive definite")
        out = self.inner.condition_on(plan, state, prior, *args)
        if self.mode == "nan":
            return out._replace(x=np.full_like(out.x, np.nan))
        return out


def test_a_failed_update_is_skipped_and_recorded(paper_params: SSHCParams) -> None:
    kernel = _Broken()
    ctl = _faults_only(paper_params, kernel=kernel)
    for _ in range(5):
        ctl.step(G(np.array([0.2, 0.0])), np.array([0.1, 0.0]))
    kernel.mode = "raise"
    out = ctl.step(G(np.array([0.2, 0.0])), np.array([0.1, 0.0]))
    assert _in_limits(out)
    last = ctl.batch.last_step
    assert last is not None and last.predicted is not None
    assert last.diagnostics["update_skipped"].tolist() == [True]
    # The prediction stands (its position projected onto the box), its covariance inflated 5 %.
    predicted = last.predicted.prior.x
    box = G.control_box
    np.testing.assert_array_equal(ctl.state.x[:, 2:], predicted[:, 2:])
    np.testing.assert_array_equal(ctl.state.x[:, :2], np.clip(predicted[:, :2], box.lower, box.upper))
    np.testing.assert_allclose(ctl.state.P, 1.05 * last.predicted.prior.P, rtol=1e-15)
    assert ctl.summary()["updates_skipped"] == 1
    kernel.mode = None
    ctl.step(G(ctl.position), np.zeros(2))
    assert ctl.summary()["updates_skipped"] == 1 and np.all(np.isfinite(ctl.state.P))
    # Without fault handling the failure is the caller's, and the state is left as it was.
    plain = SSHController(paper_params, features=(), kernel=kernel)
    plain.step(G(np.zeros(2)), np.zeros(2))
    x = plain.state.x.copy()
    kernel.mode = "raise"
    with pytest.raises(np.linalg.LinAlgError):
        plain.step(G(np.zeros(2)), np.zeros(2))
    np.testing.assert_array_equal(plain.state.x, x)


def test_a_non_finite_estimate_keeps_the_old_one(paper_params: SSHCParams) -> None:
    kernel = _Broken()
    ctl = _faults_only(paper_params, kernel=kernel)
    for _ in range(5):
        ctl.step(G(np.array([0.2, 0.0])), np.array([0.1, 0.0]))
    x, p = ctl.state.x.copy(), ctl.state.P.copy()
    kernel.mode = "nan"
    out = ctl.step(G(np.array([0.2, 0.0])), np.array([0.1, 0.0]))
    assert _in_limits(out)
    np.testing.assert_array_equal(ctl.state.x, x)
    np.testing.assert_array_equal(ctl.state.P[ctl.state.group], p[np.zeros(1, dtype=np.intp)])
    assert ctl.summary()["estimator_faults"] == 1
    plain = SSHController(paper_params, features=(), kernel=kernel)
    with pytest.raises(ValueError, match="non-finite"):
        plain.step(G(np.zeros(2)), np.zeros(2))


# -- any input -------------------------------------------------------------------------------

_ELEMENTS = st.floats(allow_nan=True, allow_infinity=True, width=64) | st.sampled_from(
    [np.nan, np.inf, -np.inf, 1e6, -1e6, 1e308, 0.0]
)
_SHAPES = st.sampled_from([(3,), (3,), (3,), (2,), (4,), (), (3, 1), (0,)])
_CMD_SHAPES = st.sampled_from([(2,), (2,), (2,), (3,), (1,), (), (1, 2)])
_INPUT = st.one_of(
    hnp.arrays(np.float64, _SHAPES, elements=_ELEMENTS),
    st.none(),
    st.lists(_ELEMENTS, min_size=0, max_size=4),
    st.sampled_from(["x", object(), [[1.0, 2.0, 3.0]], 1 + 2j]),
)
_CMD = st.one_of(
    hnp.arrays(np.float64, _CMD_SHAPES, elements=_ELEMENTS), st.none(), st.lists(_ELEMENTS, max_size=3)
)


@pytest.mark.parametrize("restarts", [False, True])
@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(steps=st.lists(st.tuples(_INPUT, _CMD), min_size=1, max_size=25))
def test_property_any_input_gives_a_clear_error_or_a_safe_command(restarts: bool, steps: list) -> None:
    # Fault handling alone, and the default controller (with both restarts).
    features = default_features() if restarts else feature_set(stall=False, rest=False)
    ctl = SSHController(default_params(G, feedback_variance=0.3), features=features)
    for feedback, command in steps:
        try:
            out = ctl.step(feedback, command)
        except ValueError as exc:
            assert "feedback" in str(exc) or "command" in str(exc)
            continue
        assert _in_limits(out), out
        assert np.all(np.isfinite(ctl.position)) and G.control_box.contains(ctl.position)
    assert ctl.summary()["estimator_faults"] == 0


def test_data_path_keeps_p_healthy_under_mixed_faults(paper_params: SSHCParams) -> None:
    """8000 steps of the full data path (gating, NaN, glitches, watchdog) on the paper's hand."""
    ctl = _faults_only(paper_params, FaultHandling(stuck_samples=25))
    plant = paper_hand()
    rng = np.random.default_rng(9)
    feedback = plant.reset(seed=rng, posture=G(np.zeros(2)))
    ctl.reset(np.zeros(2))
    for k in range(8000):
        command = np.array([0.4 * np.sin(k / 150.0), 0.3 * np.cos(k / 230.0)])
        fb = feedback.copy()
        fb[rng.random(3) < 0.3] = np.nan
        if rng.random() < 0.01:
            fb[rng.integers(3)] += 5.0
        if rng.random() < 0.05:
            command[rng.integers(2)] = rng.choice([np.nan, np.inf, 1e6])
        if (k // 500) % 10 == 9:
            command[:] = np.nan
        out = ctl.step(fb, command)
        assert _in_limits(out)
        feedback = plant.step(out)
    for p in ctl.state.P:
        assert np.abs(p - p.T).max() <= 1e-12 * np.abs(p).max()
        assert np.linalg.eigvalsh(p)[0] > 0.0
    summary = ctl.summary()
    assert summary["estimator_faults"] == 0 and summary["updates_skipped"] == 0
    assert summary["joints_gated"] + summary["jumps_rejected"] > 40 and summary["watchdog_trips"] > 0


# -- long runs -------------------------------------------------------------------------------

#: Steps of every filter in the long covariance run: 3 x 10^5 in the suite (about 35 s on two
#: cores); ``SSHC_LONG_RUN_STEPS=1000000`` runs the 10^6 steps (about 2 minutes).
LONG_RUN_STEPS = int(os.environ.get("SSHC_LONG_RUN_STEPS", "300000"))


def _long_run_settings() -> list[SSHCParams]:
    """Every distinct filter the scenarios run on the paper's hand: the defaults (all paper and
    fault scenarios), the paper's transition, the frontier's extreme Q_p scales, and the adaptive
    SSHC at its largest Q_p (nominal 3e-5 times max_scale 1e3)."""
    g = paper_synergy()
    return [
        default_params(g, feedback_variance=0.3),
        default_params(g, feedback_variance=0.3, transition="paper"),
        default_params(g, feedback_variance=0.3, q_p_scale=1e-5),
        default_params(g, feedback_variance=0.3, q_p_scale=3e-5 * 1e3),
    ]


def _mask_pool(n_joints: int, n_meas: int, rng: np.random.Generator) -> np.ndarray:
    """Row masks of the fault scenarios: clean, 30% dropouts, blackout, one dead joint, a gated
    joint, missing command components, and the watchdog hold (no feedback)."""
    pool = [np.ones(n_meas, bool)] * 8
    for _ in range(40):
        m = np.ones(n_meas, bool)
        m[:n_joints] = rng.random(n_joints) >= 0.3
        pool.append(m)
    blackout = np.ones(n_meas, bool)
    blackout[:n_joints] = False
    pool += [blackout] * 4
    for j in range(n_joints):
        m = np.ones(n_meas, bool)
        m[j] = False
        pool += [m] * 2
    for _ in range(8):
        m = np.ones(n_meas, bool)
        m[n_joints:] = rng.random(n_meas - n_joints) >= 0.2
        pool.append(m)
    return np.array(pool)


def _library_step(kernel: str, plan: FilterPlan, state: FilterState, valid: np.ndarray) -> FilterState:
    """One predict and masked update of one member through a kernel (zero measurement)."""
    k = get_kernel(kernel)
    prior = k.predict(plan, state, None)
    n_joints = plan.n_joints
    measurement = Measurement(
        np.zeros((1, n_joints)),
        np.zeros((1, plan.n_meas - n_joints)),
        valid[None, :n_joints],
        valid[None, n_joints:],
    )
    post = k.condition_on(plan, state, prior, measurement, None)
    return state._replace(x=post.x, P=post.P)


def _chain(which: list[int], seed: int, steps: int, check_steps: int = 0) -> tuple[float, float]:
    """Run the covariance recursion of the filters ``which`` of :func:`_long_run_settings` for
    ``steps`` steps as one stack; return the worst ``min eig / max eig`` and the worst relative
    symmetry error seen (checked every 10^4 steps). The first ``check_steps`` steps are compared
    with both kernels' masked update."""
    params = [_long_run_settings()[i] for i in which]
    n, n_meas, n_joints = params[0].n_state, params[0].n_measurement, params[0].n_joints
    rng = np.random.default_rng(seed)
    pool = _mask_pool(n_joints, n_meas, rng)
    f = np.stack([s.F for s in params])
    f_t = np.ascontiguousarray(np.swapaxes(f, 1, 2))
    q = np.stack([s.Q for s in params])
    big_h = measurement_model(params[0], np.zeros(n))[1]  # linear G: the same H for every filter
    r = params[0].R
    valid = pool.astype(np.float64)
    h_m = big_h[None] * valid[:, :, None]
    h_mt = np.ascontiguousarray(np.swapaxes(h_m, 1, 2))
    r_m = r[None] * (valid[:, :, None] * valid[:, None, :]) + np.eye(n_meas)[None] * (1.0 - valid)[:, None, :]
    eye = np.eye(n)
    draws = rng.integers(len(pool), size=(steps, len(params)))
    p = np.stack([initial_state(s, np.zeros(2)).belief.P for s in params])
    plans = [filter_plan(s) for s in params] if check_steps else []
    check = {
        (kernel, b): initial_filter_state(plan, np.zeros((1, 2)))
        for kernel in KERNELS
        for b, plan in enumerate(plans)
    }
    worst_min_eig, worst_sym = np.inf, 0.0
    b_n, b_m = (len(params), n, n), (len(params), n_meas, n)
    tmp, prior, a, post = (np.empty(b_n) for _ in range(4))
    hp, s_k, kr = np.empty(b_m), np.empty((len(params), n_meas, n_meas)), np.empty((len(params), n, n_meas))
    for k in range(steps):
        idx = draws[k]
        hk, hkt, rk = h_m.take(idx, axis=0), h_mt.take(idx, axis=0), r_m.take(idx, axis=0)
        # predict: F P F^T + Q, symmetrised
        np.matmul(f, p, out=tmp)
        np.matmul(tmp, f_t, out=prior)
        prior += q
        np.add(prior, np.swapaxes(prior, 1, 2), out=tmp)
        tmp *= 0.5
        prior, tmp = tmp, prior
        # update on the surviving rows: Joseph form, symmetrised
        np.matmul(hk, prior, out=hp)
        np.matmul(hp, hkt, out=s_k)
        s_k += rk
        gain_t = np.linalg.solve(s_k, hp)
        gain = np.swapaxes(gain_t, 1, 2)
        np.matmul(gain, hk, out=a)
        np.subtract(eye, a, out=a)
        np.matmul(a, prior, out=tmp)
        np.matmul(tmp, np.swapaxes(a, 1, 2), out=post)
        np.matmul(gain, rk, out=kr)
        np.matmul(kr, gain_t, out=tmp)
        post += tmp
        p = np.empty(b_n)
        np.add(post, np.swapaxes(post, 1, 2), out=p)
        p *= 0.5
        if k < check_steps:  # the same recursion through the kernels' masked update (rows dropped)
            for (kernel, b), state in check.items():
                state = _library_step(kernel, plans[b], state, pool[idx[b]])
                check[kernel, b] = state
                np.testing.assert_allclose(p[b], state.P[0], rtol=0, atol=1e-12 * np.abs(p[b]).max())
        if k % 10_000 == 0 or k == steps - 1:
            eig = np.linalg.eigvalsh(p)
            assert np.all(eig[:, 0] > 0.0), f"P lost positive definiteness at step {k}"
            worst_min_eig = min(worst_min_eig, float((eig[:, 0] / eig[:, -1]).min()))
            sym = np.abs(p - np.swapaxes(p, 1, 2)).max(axis=(1, 2)) / np.abs(p).max(axis=(1, 2))
            worst_sym = max(worst_sym, float(sym.max()))
    return worst_min_eig, worst_sym


def test_long_run_recursion_matches_the_library_update() -> None:
    _chain([0, 1, 2, 3], seed=11, steps=300, check_steps=300)


@pytest.mark.slow
def test_covariance_stays_symmetric_positive_definite_over_a_long_run() -> None:
    """:data:`LONG_RUN_STEPS` steps of every filter; the four filters run as two stacks on two
    processes."""
    start = time.perf_counter()
    context = multiprocessing.get_context("fork")
    with ProcessPoolExecutor(max_workers=2, mp_context=context) as pool:
        futures = [
            pool.submit(_chain, which, 11 + i, LONG_RUN_STEPS) for i, which in enumerate(([0, 1], [2, 3]))
        ]
        results = [fut.result() for fut in futures]
    worst_min_eig = min(r[0] for r in results)
    worst_sym = max(r[1] for r in results)
    assert worst_sym <= 1e-12
    assert worst_min_eig > 0.0
    print(
        f"{LONG_RUN_STEPS} steps x 4 filters: min eig/max eig {worst_min_eig:.3e}, "
        f"symmetry error {worst_sym:.1e}, {time.perf_counter() - start:.1f} s"
    )
