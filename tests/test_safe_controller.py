"""The fault-tolerant SSHC: input screening, watchdog, guarded output, and a property test."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from sshc.controllers.base import Controller
from sshc.controllers.safe import SafeSettings, SafeSSHController
from sshc.controllers.sshc import SSHController
from sshc.estimation.defaults import default_params
from sshc.estimation.model import SSHCParams
from sshc.plants.kinematic import paper_hand
from sshc.scenarios import paper
from sshc.scenarios.faults import NaNRegion, NaNRegionSynergy
from sshc.scenarios.simulate import simulate
from sshc.synergy.linear import paper_synergy

G = paper_synergy()
LOWER, UPPER = G.joint_limits.lower, G.joint_limits.upper


def _in_limits(q: np.ndarray) -> bool:
    return q.shape == (3,) and bool(np.all(np.isfinite(q)) and np.all(q >= LOWER) and np.all(q <= UPPER))


def test_meets_the_controller_protocol_and_matches_the_plain_sshc_on_clean_data(
    paper_params: SSHCParams,
) -> None:
    safe = SafeSSHController(paper_params)
    assert isinstance(safe, Controller)
    a = simulate(safe, paper_hand(), paper.fig5(), np.random.default_rng(3))
    b = simulate(SSHController(paper_params), paper_hand(), paper.fig5(), np.random.default_rng(3))
    np.testing.assert_allclose(a.joint_command, b.joint_command, rtol=0, atol=1e-12)
    summary = safe.summary()
    assert summary["steps"] == 600 and summary["output_faults"] == 0 and summary["estimator_faults"] == 0


def test_missing_and_absurd_feedback_are_left_out(paper_params: SSHCParams) -> None:
    ctl = SafeSSHController(paper_params)
    out = ctl.step([np.nan, 1.0, -1.0], [0.0, 0.0])
    assert _in_limits(out) and ctl.diagnostics is not None
    assert ctl.diagnostics.update.missing_feedback == (0,)
    ctl.step([1e6, 1.0, -1.0], [0.0, 0.0])
    assert ctl.diagnostics.feedback_rejected == (0,) and ctl.diagnostics.update.missing_feedback == (0,)
    ctl.step(None, [0.0, 0.0])
    assert ctl.diagnostics.update.missing_feedback == (0, 1, 2) and np.isnan(ctl.diagnostics.update.nis)


def test_dead_joints_stay_out_until_declared_alive(paper_params: SSHCParams) -> None:
    ctl = SafeSSHController(paper_params)
    ctl.declare_dead([1])
    for _ in range(3):
        ctl.step([1.0, 5.0, -1.0], [0.0, 0.0])
        assert 1 in ctl.diagnostics.update.missing_feedback and ctl.dead_joints == (1,)
    ctl.declare_alive(1)
    ctl.step([1.0, 1.0, -1.0], [0.0, 0.0])
    assert ctl.diagnostics.update.missing_feedback == ()
    with pytest.raises(ValueError, match="joints"):
        ctl.declare_dead([3])


def test_bad_commands_are_rejected_counted_and_never_integrated(paper_params: SSHCParams) -> None:
    ctl = SafeSSHController(paper_params)
    ctl.reset(np.array([0.5, -0.5]))
    before = ctl.position
    for bad in ([np.inf, 0.0], [-np.inf, 0.0], [1e6, 0.0], [0.0, -1e6]):
        ctl.step(G(before), bad)
    assert ctl.summary()["commands_rejected"] == 4
    assert np.linalg.norm(ctl.position - before) < 1e-3
    ctl.step(G(before), [np.nan, 0.0])
    assert ctl.diagnostics.commands_missing == (0,)


def test_watchdog_stops_the_hand_and_a_valid_command_resumes(paper_params: SSHCParams) -> None:
    held = []
    for seed in (0, 1):
        ctl = SafeSSHController(paper_params, SafeSettings(watchdog_s=0.1))
        ctl.reset(np.array([0.2, -0.2]))
        for _ in range(25):
            ctl.step(G(ctl.position), [0.5, 0.0])
        for _ in range(5):
            ctl.step(G(ctl.position), None)
        assert ctl.diagnostics.watchdog == (0, 1) and ctl.diagnostics.hold
        start = ctl.position
        rng = np.random.default_rng(seed)
        for _ in range(50):
            ctl.step(G(start) + rng.normal(0, 0.5, 3), None)
        # The planned slots settle to zero (a few thousandths); the feedback noise has no say.
        assert np.linalg.norm(ctl.position - start) < 0.005
        held.append(ctl.position)
        assert ctl.summary()["watchdog_trips"] == 2
        ctl.step(G(start), [0.5, 0.0])
        assert ctl.diagnostics.watchdog == () and not ctl.diagnostics.hold
    np.testing.assert_array_equal(held[0], held[1])


def test_output_is_held_when_g_fails() -> None:
    g = NaNRegionSynergy(G, NaNRegion((0.35, -np.inf), (0.45, np.inf)))
    ctl = SafeSSHController(default_params(g))
    outputs = [ctl.step(G(ctl.position), [1.0, 0.0]) for _ in range(60)]
    assert all(_in_limits(q) for q in outputs)
    summary = ctl.summary()
    assert summary["output_faults"] > 0 and summary["model_faults"] > 0 and summary["estimator_faults"] == 0
    assert ctl.position[0] > 0.45  # it went on through the region


def test_construction_and_inputs_are_validated(paper_params: SSHCParams) -> None:
    with pytest.raises(ValueError, match="params"):
        SafeSSHController("params")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="settings"):
        SafeSSHController(paper_params, settings=1)  # type: ignore[arg-type]
    for kwargs, message in [
        ({"watchdog_s": 0.0}, "watchdog_s"),
        ({"max_command": np.inf}, "max_command"),
        ({"stuck_samples": 1}, "stuck_samples"),
    ]:
        with pytest.raises(ValueError, match=message):
            SafeSettings(**kwargs)  # type: ignore[arg-type]
    ctl = SafeSSHController(paper_params)
    with pytest.raises(ValueError, match=r"feedback: expected shape \(3,\)"):
        ctl.step(np.zeros(4), np.zeros(2))
    with pytest.raises(ValueError, match="command: expected a numeric vector"):
        ctl.step(np.zeros(3), "fast")


def test_a_stuck_sensor_is_detected_when_enabled(paper_params: SSHCParams) -> None:
    ctl = SafeSSHController(paper_params, SafeSettings(stuck_samples=5))
    rng = np.random.default_rng(1)
    for _ in range(8):
        ctl.step(np.array([0.7, *rng.normal(0, 0.5, 2)]), [0.0, 0.0])
    assert ctl.diagnostics.stuck_joints == (0,) and 0 in ctl.diagnostics.update.missing_feedback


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


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(steps=st.lists(st.tuples(_INPUT, _CMD), min_size=1, max_size=25))
def test_property_any_input_gives_a_clear_error_or_a_safe_command(steps: list) -> None:
    ctl = SafeSSHController(default_params(G))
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
    ctl = SafeSSHController(paper_params, SafeSettings(stuck_samples=25))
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
    p = ctl.state.filter.belief.P
    assert np.abs(p - p.T).max() <= 1e-12 * np.abs(p).max()
    assert np.linalg.eigvalsh(p)[0] > 0.0
    summary = ctl.summary()
    assert summary["estimator_faults"] == 0 and summary["updates_skipped"] == 0
    assert summary["joints_gated"] > 40 and summary["watchdog_trips"] > 0
