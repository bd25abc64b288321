"""One member's evidence on Python floats (``reduced_position_row``, ``Step.evidence_row``) against
the arrays' numbers."""

from __future__ import annotations

import numpy as np
import pytest

from sshc.estimation.defaults import default_params
from sshc.estimation.plan import filter_plan
from sshc.features.base import Step
from sshc.features.evidence import (
    reduced_evidence,
    reduced_information,
    reduced_position_row,
    reduced_positions,
)
from sshc.synergy.base import Box
from sshc.synergy.linear import LinearSynergy, paper_synergy


def _affine(seed: int, n_joints: int, n_controls: int) -> LinearSynergy:
    rng = np.random.default_rng(seed)
    return LinearSynergy(
        rng.normal(scale=0.3, size=n_joints),
        rng.normal(scale=0.5, size=(n_joints, n_controls)),
        Box.uniform(n_controls, -1.0, 1.0),
        Box.uniform(n_joints, -3.0, 3.0),
    )


@pytest.mark.parametrize(
    "synergy",
    [
        paper_synergy(),
        _affine(1, 4, 2),
        _affine(2, 3, 1),
        _affine(4, 2, 2),
        _affine(6, 1, 1),
        _affine(3, 20, 3),
    ],
    ids=["paper", "4x2", "3x1", "2x2", "1x1", "20x3 (numpy's call)"],
)
def test_a_reading_reduced_on_floats_is_the_arrays_bit_for_bit(synergy: LinearSynergy) -> None:
    red = filter_plan(default_params(synergy, feedback_variance=0.3)).reduction(0)
    assert red is not None
    rng = np.random.default_rng(5)
    n = red.t_map.shape[1]
    readings = rng.normal(size=(500, n)) * np.logspace(-6, 6, 500)[:, None]
    readings[::7, 0] = 0.0
    for row in readings:
        got = reduced_position_row(red, row.tolist())
        assert all(type(v) is float for v in got)
        assert got == reduced_positions(red, row[None])[0].tolist()
    assert reduced_information(red) is reduced_evidence(red, readings[:1]).information


def test_a_steps_evidence_row_is_its_evidence() -> None:
    params = default_params(paper_synergy(), feedback_variance=0.3)
    plan = filter_plan(params)
    from sshc.controllers.sshc import SSHController

    state = SSHController(params).batch._state
    command = np.zeros((1, 2))
    for feedback, finite in (([[0.3, -0.2, 0.5]], True), ([[0.3, np.nan, 0.5]], False)):
        fresh, told = (
            Step(plan, state, np.array(feedback), command),
            Step(plan, state, np.array(feedback), command),
        )
        fresh.feedback_finite = told.feedback_finite = finite
        z, information = fresh.evidence_row()
        located = told.evidence()
        assert z == located.positions.tolist()[0]
        assert np.array_equal(information, located.information)
        assert told.evidence_row()[1] is located.information  # computed once: its own numbers
