"""The held step's shortcuts give the general paths' results bit for bit.

A held step (the command stale or missing, the watchdog holding the hand, and/or the feedback
missing) takes shortcuts: the general update's factors remembered with the predicted covariance,
no evidence located from no rows, the screen of a hold going on, the noise factor of a member
that uses no feedback. Each is compared with the path it replaces.
"""

from __future__ import annotations

import numpy as np
import pytest

import sshc.features.faults as faults
from sshc.controllers.sshc import SSHController
from sshc.estimation.defaults import default_params
from sshc.estimation.model import SSHCParams
from sshc.features.base import Step
from sshc.features.evidence import evidence_from, feedback_evidence
from sshc.features.faults import FaultHandling
from sshc.synergy.base import Box, SynergyMap
from sshc.synergy.builtin import builtin_roc_synergy
from sshc.synergy.limited import JointLimitedSynergy
from sshc.synergy.linear import LinearSynergy, paper_synergy

STEPS = 900


def _held_streams(n: int, m: int, seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Motion and rest with long holds: commands NaN, feedback NaN, both, None, partly missing."""
    rng = np.random.default_rng(seed)
    t = np.arange(STEPS)
    command = np.stack([0.5 * np.sin(2 * np.pi * t / (90 + 17 * i)) for i in range(m)], axis=1)
    command[(t // 120) % 3 == 1] = 0.0
    feedback = 0.3 + 0.4 * np.sin(2 * np.pi * t / 300)[:, None] + rng.normal(0.0, 0.3, (STEPS, n))
    command[100:300] = np.nan
    feedback[350:520] = np.nan
    command[560:700] = np.nan
    feedback[620:760] = np.nan
    command[780:800, 0] = np.nan
    command[300:310] = 1e300  # rejected, not missing, during and after a hold
    feedback[rng.random((STEPS, n)) < 0.03] = np.nan
    no_command, no_feedback = np.zeros(STEPS, dtype=bool), np.zeros(STEPS, dtype=bool)
    no_command[820:860] = True
    no_feedback[840:880] = True
    return feedback, command, no_feedback, no_command


def _general_noise(self: FaultHandling, state: object, step: Step) -> np.ndarray | None:
    """The noise hook's general form (every member's usable rows looked at)."""
    if step.feedback_valid is None and (step.hold is step.no_hold or not step.hold.any()):
        return None
    blind = step.hold | ~np.any(step.usable_feedback(), axis=1)
    if not blind.any():
        return None
    step.diagnostics["blind"] = blind
    return np.where(blind, 0.0, 1.0)


def _run(params: SSHCParams, streams: tuple[np.ndarray, ...], general: bool) -> list[tuple[np.ndarray, ...]]:
    ctl = SSHController(params)
    ctl.batch.plan.memo.clear()
    feedback, command, no_feedback, no_command = streams
    out: list[tuple[np.ndarray, ...]] = []
    for k in range(STEPS):
        if general:
            ctl.batch.plan.memo.clear()  # no remembered factors: every update formed again
        q = ctl.step(None if no_feedback[k] else feedback[k], None if no_command[k] else command[k])
        out.append((q, ctl.state.x.copy(), np.array(ctl.state.P)))
        if k == 290 and not general and ctl.batch.plan.affine is not None:  # in a hold: its factors kept
            memo = ctl.batch.plan.memo
            assert any(isinstance(key, tuple) for entry in memo.values() for key in entry[1])
    summary = ctl.summary()
    out.append((np.array([summary[key] for key in sorted(summary)]),))
    return out


def _maps() -> list[SynergyMap]:
    rng = np.random.default_rng(21)
    affine = LinearSynergy(
        rng.normal(scale=0.3, size=6),
        rng.normal(scale=0.5, size=(6, 3)),
        Box.uniform(3, -1.0, 1.0),
        Box.uniform(6, -3.0, 3.0),
    )
    roc = JointLimitedSynergy(builtin_roc_synergy(("Power Grasp", "Tip Grasp")))
    return [paper_synergy(), affine, roc]


@pytest.mark.parametrize("index", [0, 1, 2])
def test_held_steps_are_the_general_paths_bit_for_bit(index: int, monkeypatch: pytest.MonkeyPatch) -> None:
    synergy = _maps()[index]
    params = default_params(synergy, feedback_variance=0.3 if index < 2 else 4e-4)
    streams = _held_streams(params.n_joints, params.n_controls, index)
    fast = _run(params, streams, general=False)
    with monkeypatch.context() as patch:
        patch.setattr(faults, "held_on", lambda *args: None)
        patch.setattr(FaultHandling, "noise", _general_noise)
        general = _run(params, streams, general=True)
    for k, (a, b) in enumerate(zip(fast, general, strict=True)):
        for x, y in zip(a, b, strict=True):
            assert np.array_equal(x, y, equal_nan=True), k
            assert np.array_equal(np.signbit(x), np.signbit(y)), k


def test_no_rows_locate_the_hand_where_the_general_form_does() -> None:
    rng = np.random.default_rng(22)
    for synergy in _maps():
        params = default_params(synergy, feedback_variance=0.3)
        ctl = SSHController(params)
        plan, state = ctl.batch.plan, ctl.state
        m, n = plan.n_controls, plan.n_joints
        for _ in range(20):
            x = state.x.copy()
            x[:, :m] = rng.uniform(-1.0, 1.0, (1, m)) * rng.choice([-0.0, 1.0], (1, m))
            moved = state._replace(x=x)
            feedback = rng.normal(0.0, 1.0, (1, n))
            feedback[rng.random((1, n)) < 0.3] = np.nan
            none = np.zeros((1, n), dtype=bool)
            fast = feedback_evidence(plan, moved, feedback, none)
            p = np.ascontiguousarray(x[:, :m])
            general = evidence_from(plan, p, moved.group_param[moved.group], feedback, none)
            for a, b in zip(fast, general, strict=True):
                assert np.array_equal(a, b) and np.array_equal(np.signbit(a), np.signbit(b))


def test_the_held_step_whole_is_the_stages_step_bit_for_bit() -> None:
    # The kernel's whole held step against predict, condition and finish (both with the memo).
    params = default_params(paper_synergy(), feedback_variance=0.3)
    streams = _held_streams(params.n_joints, params.n_controls, 5)
    whole, stages = SSHController(params), SSHController(params)
    stages.batch._fused = None  # every step through the stages
    feedback, command, no_feedback, no_command = streams
    for k in range(STEPS):
        fb, cmd = None if no_feedback[k] else feedback[k], None if no_command[k] else command[k]
        assert np.array_equal(whole.step(fb, cmd), stages.step(fb, cmd)), k
        assert np.array_equal(whole.state.x, stages.state.x), k
        assert np.array_equal(whole.state.P, stages.state.P), k
    assert whole.summary() == stages.summary()
