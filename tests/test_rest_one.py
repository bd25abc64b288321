"""One member's rest model on Python numbers (sshc.features.rest_one) against the batch form."""

from __future__ import annotations

import copy

import numpy as np
import pytest

import sshc.features.rest_state as rest_state
from sshc.controllers.sshc import SSHController
from sshc.estimation.defaults import default_params
from sshc.estimation.layout import FilterState, initial_filter_state
from sshc.estimation.plan import FilterPlan, filter_plan
from sshc.features.base import Step
from sshc.features.rest import RestHold
from sshc.features.rest_state import OneRest, RestState, as_rest_state, one_rest
from sshc.features.sets import rest_features
from sshc.synergy.linear import paper_synergy

NOISE_SD = float(np.sqrt(0.3))


def _streams(seed: int, steps: int, members: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """Feedback (T, B, 3) and commands (T, B, 2): long rests with pushes of every joint both ways,
    bursts of command, lost (NaN) and absurd readings, NaN commands (each member its own noise
    and pushes; readings lost on the same joints and steps, so that every member's evidence is
    located from the same rows)."""
    rng = np.random.default_rng(seed)
    g = paper_synergy()
    feedback = g(np.array([0.4, -0.3])) + rng.normal(0.0, NOISE_SD, (steps, members, 3))
    for start in range(150, steps - 100, 230):
        length = int(rng.integers(40, 100))
        feedback[start : start + length, :, int(rng.integers(3))] += rng.choice([-1.0, 1.0]) * 0.9
    feedback[np.repeat(rng.random((steps, 1, 3)) < 0.03, members, axis=1)] = np.nan
    feedback[rng.random((steps, members, 3)) < 0.005] += 30.0
    command = np.zeros((steps, members, 2))
    command[(np.arange(steps) % 700) < 25] = 0.3
    command[rng.random((steps, members, 2)) < 0.01] = np.nan
    return feedback, command


def _batch_form(ctl: SSHController) -> None:
    """Put the controller's rest model in the batch form (its RestState for B = 1)."""
    states = ctl.batch._feature_states
    k = ctl.feature_names.index("rest_hold")
    states[k] = as_rest_state(states[k])


def _same_state(a: RestState, b: RestState, member: int = 0) -> None:
    for name in ("rest", "held", "reference", "directions", "gain", "sizes", "restarts"):
        assert np.array_equal(getattr(a, name)[0], getattr(b, name)[member]), name
    for name, x, y in zip(a.tracks._fields, a.tracks, b.tracks, strict=True):
        assert np.array_equal(x[0], y[member], equal_nan=True), name


@pytest.mark.parametrize(
    "rest",
    [RestHold(), RestHold(per_direction=False, threshold=8.0), RestHold(push_test=False)],
    ids=["default", "single size", "no push test"],
)
def test_one_member_steps_as_the_batch_form_of_one_bit_for_bit(
    rest: RestHold, monkeypatch: pytest.MonkeyPatch
) -> None:
    # The same controller, its rest model in the one-member form (the default for B = 1) and in
    # the batch form: every output, mean, covariance, count and the rest model's state are the
    # same bits. A short log keeps the log's restarts from the oldest onset in the test.
    monkeypatch.setattr(rest_state, "LOG_KEEP", 16)
    params = default_params(paper_synergy(), feedback_variance=NOISE_SD**2)
    one, batch = (
        SSHController(params, features=rest_features(rest)),
        SSHController(params, features=rest_features(rest)),
    )
    assert isinstance(one.batch._feature_states[-1], OneRest)
    _batch_form(batch)
    feedback, command = _streams(1, 2500)
    for k in range(2500):
        a, b = one.step(feedback[k, 0], command[k, 0]), batch.step(feedback[k, 0], command[k, 0])
        assert np.array_equal(a, b), k
        assert np.array_equal(one.state.x, batch.state.x), k
        assert np.array_equal(one.state.P, batch.state.P), k
        if k % 97 == 0:
            _same_state(one.feature_state("rest_hold"), batch.feature_state("rest_hold"))
    _same_state(one.feature_state("rest_hold"), batch.feature_state("rest_hold"))
    assert one.summary() == batch.summary()
    if rest.push_test:
        assert one.summary()["push_restarts"] >= 3  # the pushes were found
    assert one.summary()["rest_held_steps"] > 1500


def _filter_state(plan: FilterPlan, x: np.ndarray) -> FilterState:
    state = initial_filter_state(plan, x[:, :2], share=False)
    return state._replace(x=x)


def test_one_member_decides_as_a_member_of_a_batch_bit_for_bit() -> None:
    # The hooks alone, on one member (the one-member form) and on member 0 of a batch of two (the
    # batch form) given the same inputs; the filter's update between the hooks is a random move of
    # the means, the same for both. Every mean, restart and field of the state are the same bits.
    rest = RestHold()
    g = paper_synergy()
    plan = filter_plan((default_params(g, feedback_variance=NOISE_SD**2),))
    feedback, command = _streams(2, 1500, members=2)
    one = rest.start(plan, np.zeros((1, 2)))
    both = rest.start(plan, np.zeros((2, 2)))
    assert isinstance(one, OneRest) and isinstance(both, RestState)
    x_one: np.ndarray = np.zeros((1, plan.n_state))
    x_both: np.ndarray = np.zeros((2, plan.n_state))
    moves = np.random.default_rng(3).normal(0.0, 0.01, (1500, 2, plan.n_state))
    restarts = 0
    for k in range(1500):
        steps = (
            Step(plan, _filter_state(plan, x_one), feedback[k, :1], command[k, :1]),
            Step(plan, _filter_state(plan, x_both), feedback[k], command[k]),
        )
        for step in steps:
            step.feedback_finite = bool(np.isfinite(step.feedback).all())
            step.command_finite = bool(np.isfinite(step.command).all())
        one = rest.restart(one, steps[0])
        both = rest.restart(both, steps[1])
        assert np.array_equal(steps[0].state.x[0], steps[1].state.x[0]), k
        fired = [bool(s.diagnostics.get("push_restarts", np.zeros(2, bool))[0]) for s in steps]
        assert fired[0] == fired[1], k
        restarts += fired[0]
        for step in steps:
            step.started()  # the prediction starts from the restarted state
            step.state = step.state._replace(x=step.state.x + moves[k, : step.size])
        one = rest.after(one, steps[0])
        both = rest.after(both, steps[1])
        x_one, x_both = steps[0].state.x, steps[1].state.x
        assert np.array_equal(x_one[0], x_both[0]), k
        if k % 50 == 0:
            _same_state(rest.settled(one), rest.settled(both))
    _same_state(rest.settled(one), rest.settled(both))
    assert restarts >= 3


def test_the_two_forms_convert_exactly() -> None:
    # A state from the middle of a rest (onsets in the log, a running mean) converts to the batch
    # form and back to a state that steps on as the first.
    params = default_params(paper_synergy(), feedback_variance=NOISE_SD**2)
    ctl = SSHController(params, features=rest_features())
    feedback, command = _streams(4, 900)
    for k in range(600):
        ctl.step(feedback[k, 0], command[k, 0])
    batch = ctl.feature_state("rest_hold")
    again = one_rest(batch, ctl.batch._feature_states[-1].bounds)
    _same_state(as_rest_state(again), batch)
    twin = copy.deepcopy(ctl)
    twin.batch._feature_states[-1] = again
    for k in range(600, 900):
        assert np.array_equal(
            ctl.step(feedback[k, 0], command[k, 0]), twin.step(feedback[k, 0], command[k, 0])
        ), k
    _same_state(ctl.feature_state("rest_hold"), twin.feature_state("rest_hold"))
