"""Innovation gating of the feedback (sshc.features.gating), alone and in the controller."""

from __future__ import annotations

import numpy as np
import pytest

from sshc.controllers.sshc import BatchedSSHC, SSHController, feature_set
from sshc.estimation.defaults import default_params
from sshc.estimation.model import SSHCParams
from sshc.features.faults import FaultHandling
from sshc.features.gating import Gating, gate_feedback, passed_runs
from sshc.synergy.linear import paper_synergy

G = paper_synergy()


def _faults_only(params: SSHCParams, gating: Gating | None = None) -> SSHController:
    """The filter with fault handling alone (gating settings ``gating``, default ``Gating()``)."""
    faults = FaultHandling() if gating is None else FaultHandling(gating=gating)
    return SSHController(params, features=feature_set(faults=faults, stall=False, rest=False))


def test_gate_rejects_one_spiking_joint_only() -> None:
    settings = Gating()
    s_f = np.eye(3) * 0.3
    e = np.array([0.1, 5.0, -0.2])  # +5 on joint 1: 9 sd
    gate = gate_feedback(settings, e, s_f, np.ones(3, bool), np.zeros(3, np.int64), 0)
    assert gate.gated == (1,) and gate.accepted.tolist() == [True, False, True]
    assert not gate.block_gated and gate.nis_dof == 2
    clean = gate_feedback(
        settings, np.array([0.3, -0.4, 0.2]), s_f, np.ones(3, bool), np.zeros(3, np.int64), 0
    )
    assert clean.gated == () and clean.accepted.all() and clean.joint_run.tolist() == [0, 0, 0]


def test_gate_readmits_a_persistent_change_and_huber_weights() -> None:
    settings = Gating(readmit_after=3)
    s_f, e, run, block = np.eye(3) * 0.3, np.array([0.0, 4.0, 0.0]), np.zeros(3, np.int64), 0
    accepted = []
    for _ in range(5):
        gate = gate_feedback(settings, e, s_f, np.ones(3, bool), run, block)
        run, block = gate.joint_run, gate.block_run
        accepted.append(bool(gate.accepted[1]))
    assert accepted == [False, False, False, True, True]
    huber = gate_feedback(Gating(huber=True), e, s_f, np.ones(3, bool), np.zeros(3, np.int64), 0)
    assert huber.accepted.all() and huber.weighted == (1,)
    assert huber.r_scale[1] == pytest.approx(4.0 / np.sqrt(0.3) / 4.0)


def test_a_readmitted_joint_is_not_gated_again_by_one_noisy_pass() -> None:
    settings = Gating(readmit_after=3)
    s_f, run = np.eye(3) * 0.3, np.zeros(3, np.int64)
    change, calm = np.array([0.0, 4.0, 0.0]), np.zeros(3)
    accepted = []
    for e in [change] * 5 + [calm] + [change] * 2 + [calm] * 4 + [change]:
        gate = gate_feedback(settings, e, s_f, np.ones(3, bool), run, 0)
        run = gate.joint_run
        accepted.append(bool(gate.accepted[1]))
    # Gated three times, then read; one pass does not make it gateable again; the count is capped
    # at 6, so four passes in a row bring it below 3 (reset to 0) and the next failure is gated.
    assert accepted == [False, False, False] + [True] * 9 + [False]
    assert run.tolist() == [0, 1, 0]


def test_passed_runs_is_what_gate_feedback_does_on_a_clean_step() -> None:
    # The controller skips the gate on steps whose NIS is below both thresholds and moves the
    # counts on with passed_runs: it must agree with gate_feedback on such a step.
    settings = Gating(readmit_after=3)
    s_f, calm = np.eye(3) * 0.3, np.array([0.1, -0.1, 0.05])
    valid = np.array([True, True, False])
    for start in ([0, 0, 0], [1, 2, 5], [6, 3, 4], [2, 6, 6]):
        run = np.array(start, dtype=np.int64)
        gate = gate_feedback(settings, calm, s_f, valid, run, 0)
        np.testing.assert_array_equal(passed_runs(run, valid, settings.readmit_after), gate.joint_run)
        assert gate.joint_run[2] == run[2]  # a joint not read keeps its count


def test_false_rejection_rate_matches_the_documented_threshold() -> None:
    rng = np.random.default_rng(5)
    settings, s_f = Gating(), np.array([[0.3, 0.05, 0.0], [0.05, 0.3, 0.02], [0.0, 0.02, 0.3]])
    chol = np.linalg.cholesky(s_f)
    samples = 20000
    rejected = 0
    for e in rng.normal(size=(samples, 3)) @ chol.T:
        rejected += len(gate_feedback(settings, e, s_f, np.ones(3, bool), np.zeros(3, np.int64), 0).gated)
    # 6.3e-5 per joint and sample: about 4 expected here.
    assert rejected <= 15


def test_settings_are_validated() -> None:
    for kwargs, message in [
        ({"joint_threshold": 0.0}, "joint_threshold"),
        ({"nis_false_alarm": 1.0}, "nis_false_alarm"),
        ({"readmit_after": 0}, "readmit_after"),
        ({"huber": 1}, "huber"),
        ({"after_restart_s": -0.1}, "after_restart_s"),
        ({"after_restart_s": float("nan")}, "after_restart_s"),
        ({"after_restart_s": "1"}, "after_restart_s"),
        ({"after_restart_s": True}, "after_restart_s"),
        ({"outlier_after_s": -1.0}, "outlier_after_s"),
        ({"outlier_after_s": float("inf")}, "outlier_after_s"),
        ({"outlier_after_s": "0.5"}, "outlier_after_s"),
    ]:
        with pytest.raises(ValueError, match=message):
            Gating(**kwargs)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="gating"):
        FaultHandling(gating=1)  # type: ignore[arg-type]


def test_the_controller_gates_a_spike_and_counts_it(paper_params: SSHCParams) -> None:
    ctl = _faults_only(paper_params)
    start = np.array([0.5, -0.5])
    ctl.reset(start)
    rng = np.random.default_rng(4)
    for _ in range(20):
        ctl.step(G(start) + rng.normal(0, 0.1, 3), np.zeros(2))
    assert ctl.summary()["joints_gated"] == 0
    spiked = G(start) + np.array([0.0, 5.0, 0.0])
    before = ctl.position
    ctl.step(spiked, np.zeros(2))
    last = ctl.batch.last_step
    assert last is not None and last.feedback_used is not None
    assert last.feedback_used[0].tolist() == [True, False, True]
    # A one-sample jump is left out before the gate sees it (and before the restarts weigh it).
    assert ctl.summary()["jumps_rejected"] + ctl.summary()["joints_gated"] == 1
    assert np.linalg.norm(ctl.position - before) < 1e-3  # the spike did not move the hand
    # Without gating the same spike moves it.
    ungated = SSHController(
        paper_params, features=feature_set(faults=FaultHandling(gating=None), stall=False, rest=False)
    )
    ungated.reset(start)
    rng = np.random.default_rng(4)
    for _ in range(20):
        ungated.step(G(start) + rng.normal(0, 0.1, 3), np.zeros(2))
    ungated.step(spiked, np.zeros(2))
    assert np.linalg.norm(ungated.position - before) > 0.02
    assert ungated.summary()["joints_gated"] == 0


def test_the_controller_readmits_a_persistent_offset(paper_params: SSHCParams) -> None:
    # A joint offset by a constant 4 (a real change, say a contact) is gated readmit_after times in
    # a row, then read again, and the hand follows it.
    ctl = _faults_only(paper_params, Gating(readmit_after=5))
    start = np.array([0.5, -0.5])
    ctl.reset(start)
    moved = G(start) + np.array([0.0, 4.0, 0.0])
    used = []
    for _ in range(15):
        ctl.step(moved, np.zeros(2))
        last = ctl.batch.last_step
        assert last is not None and last.feedback_used is not None
        used.append(bool(last.feedback_used[0, 1]))
    assert used[:5] == [False] * 5 and all(used[5:])
    summary = ctl.summary()
    assert summary["joints_gated"] == 5 and summary["joints_readmitted"] >= 1


def test_a_block_far_from_the_estimate_is_gated_as_a_whole(paper_params: SSHCParams) -> None:
    # Joints 1 and 2 each 2.8 / sqrt(2) = 2.0 away (3.6 sd) in a direction the manifold cannot
    # explain: no joint passes the per-joint gate (4 sd), but the block's NIS (26) passes the
    # chi-square threshold for 3 degrees of freedom at 1e-4 (21.1). The block gate is off by
    # default (it also drops a real contact's evidence); asked for, it acts.
    ctl = SSHController(
        paper_params,
        features=feature_set(faults=FaultHandling(gating=Gating(block=True)), stall=False, rest=False),
    )
    start = np.array([0.5, -0.5])
    ctl.reset(start)
    ctl.step(G(start), np.zeros(2))
    normal = np.array([0.0, 1.0, 1.0]) / np.sqrt(2.0)  # orthogonal to both columns of W
    assert np.allclose(G.weights.T @ normal, 0.0)
    ctl.step(G(start) + 2.8 * normal, np.zeros(2))
    summary = ctl.summary()
    assert summary["blocks_gated"] == 1 and summary["joints_gated"] == 0
    last = ctl.batch.last_step
    assert last is not None and last.feedback_used is not None and not last.feedback_used.any()


def test_default_params_gate_nothing_on_clean_noise() -> None:
    params = default_params(G, feedback_variance=0.3)
    ctl = _faults_only(params)
    start = np.array([0.3, -0.2])
    ctl.reset(start)
    rng = np.random.default_rng(7)
    for _ in range(500):
        ctl.step(G(start) + rng.normal(0, np.sqrt(0.3), 3), np.zeros(2))
    summary = ctl.summary()
    # 1500 joint samples at 6.3e-5 each: 0.1 expected rejections; the block gate at 1e-4 per step.
    assert summary["joints_gated"] <= 2 and summary["blocks_gated"] <= 2


def _reversing_motion(steps: int, seed: int, variance: float) -> tuple[np.ndarray, np.ndarray]:
    """Commands sweeping both coordinates back and forth across the box (5 % noise on them) and
    the feedback of a hand that follows them, clipped to the box, ``d_f + d_c = 4`` samples late."""
    rng = np.random.default_rng(seed)
    box = G.control_box
    dt = 0.02
    t = np.arange(steps)[:, None] * dt
    period = rng.uniform(2.0, 4.0, size=2)
    amplitude = np.pi * (box.upper - box.lower) / period
    command = amplitude * np.sin(2.0 * np.pi * t / period + rng.uniform(0.0, 0.5 * np.pi, size=2))
    command = command + 0.05 * amplitude * rng.standard_normal(command.shape)
    position = np.empty_like(command)
    p = box.clip(np.zeros(2))
    for k in range(steps):
        p = box.clip(p + dt * command[k])
        position[k] = p
    seen = position[np.maximum(np.arange(steps) - 4, 0)]
    feedback = G.evaluate_batch(seen) + rng.normal(0.0, np.sqrt(variance), (steps, G.n_joints))
    return feedback, command


def _gates_after_restarts(gating: Gating, feedback: np.ndarray, command: np.ndarray) -> tuple[int, int, int]:
    """(steps whose gate left a joint out within the grace after a stall restart, steps whose gate
    left one out later, stall restarts) of the default controller with ``gating``."""
    params = default_params(G, feedback_variance=0.0004)
    ctl = SSHController(params, features=feature_set(faults=FaultHandling(gating=gating)))
    grace = int(np.ceil(Gating().after_restart_s / params.dt - 1e-9))
    last_restart, within, later, restarts, seen = -(10**9), 0, 0, 0, 0.0
    for k in range(len(command)):
        ctl.step(feedback[k], command[k])
        step = ctl.batch.last_step
        assert step is not None
        if "stall_restarts" in step.diagnostics:
            last_restart, restarts = k, restarts + 1
        gated = ctl.summary()["joints_gated"]
        if gated > seen:  # the gate left a joint out (the screen's rejections are counted apart)
            if k - last_restart < grace:
                within += 1
            else:
                later += 1
        seen = gated
    return within, later, restarts


def test_the_gate_is_open_while_a_restart_is_taken_in() -> None:
    # At a reversal in continuous free motion the stall restart may overshoot; the readings that
    # then disagree with the estimate correct the restart, and the gate must not reject them.
    feedback, command = _reversing_motion(3000, 3, 0.0004)
    within, later, restarts = _gates_after_restarts(Gating(), feedback, command)
    closed_within, closed_later, closed_restarts = _gates_after_restarts(
        Gating(after_restart_s=0.0), feedback, command
    )
    assert restarts > 20 and closed_restarts > 20  # the scenario reverses often
    assert closed_within >= 2  # without the grace the gate fires on the restarts' own error
    assert within == 0
    assert later <= closed_later + 1  # and the gate still acts elsewhere as before


def test_one_members_grace_leaves_the_others_gate_as_it_was() -> None:
    # Batched members are independent: member 0 reverses (restarts), member 1 rests with a spike
    # on one joint; stepped together they equal each stepped alone, counts included.
    params = default_params(G, feedback_variance=0.0004)
    moving_fb, moving_cmd = _reversing_motion(600, 5, 0.0004)
    rng = np.random.default_rng(6)
    resting_fb = G.evaluate_batch(np.full((600, 2), [0.3, -0.3])) + rng.normal(0.0, 0.02, (600, 3))
    resting_fb[400, 1] += 0.3  # 15 sd on one joint
    resting_cmd = np.zeros((600, 2))
    batch = BatchedSSHC(params, 2)
    alone = [SSHController(params), SSHController(params)]
    for k in range(600):
        out = batch.step(np.stack([moving_fb[k], resting_fb[k]]), np.stack([moving_cmd[k], resting_cmd[k]]))
        one = alone[0].step(moving_fb[k], moving_cmd[k])
        two = alone[1].step(resting_fb[k], resting_cmd[k])
        np.testing.assert_allclose(out, np.stack([one, two]), rtol=0, atol=1e-12)
    summary = batch.summary()
    assert summary["stall_restarts"] == alone[0].summary()["stall_restarts"] > 0
    assert summary["joints_gated"] == alone[0].summary()["joints_gated"] + alone[1].summary()["joints_gated"]
    assert alone[1].summary()["joints_gated"] >= 1
