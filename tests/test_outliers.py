"""A reading left out for one sample (a jump, a gated reading): the mean is updated without it, the
covariance as if it had been read (sshc.controllers.stepping)."""

from __future__ import annotations

import numpy as np
import pytest

from sshc.controllers.sshc import BatchedSSHC, SSHController, feature_set
from sshc.estimation.defaults import default_params
from sshc.estimation.filter import condition_step, finish_step, predict_step
from sshc.features.faults import FaultHandling
from sshc.synergy.linear import paper_synergy

G = paper_synergy()
PARAMS = default_params(G, feedback_variance=0.3)
START = np.array([0.3, -0.2])
SD = np.sqrt(0.3)
#: ``{step: (joint, value)}``: joint 1 read 9 sd off for one sample, a jump the screen leaves out.
SPIKE = {300: (1, G(START)[1] + 9.0 * SD)}
#: Joint 1 read 3, 8 and 3 sd off, without noise: no reading jumps from the one before it, and
#: the second fails the gate.
RAMP = {k: (1, G(START)[1] + a * SD) for k, a in ((299, 3.0), (300, 8.0), (301, 3.0))}


def _stream(steps: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return G(START) + rng.normal(0.0, np.sqrt(0.3), (steps, 3))


def _faults_only(kernel: str = "structured") -> SSHController:
    features = feature_set(faults=FaultHandling(), stall=False, rest=False)
    ctl = SSHController(PARAMS, features=features, kernel=kernel)
    ctl.reset(START)
    return ctl


Run = tuple[list, SSHController, SSHController, list[bool]]


def _left_out(
    readings: dict[int, tuple[int, float]], steps: int = 400, seed: int = 3, kernel: str = "structured"
) -> Run:
    """Two controllers on one clean stream, the first with ``readings`` ``{step: (joint, value)}``
    in it: the steps the first left a reading out at, both controllers, and at each step whether
    their covariances were the same bits."""
    clean = _stream(steps, seed)
    off = clean.copy()
    for k, (joint, value) in readings.items():
        off[k, joint] = value
    a, b = _faults_only(kernel), _faults_only(kernel)
    left_out, same = [], []
    for k in range(steps):
        a.step(off[k], np.zeros(2))
        b.step(clean[k], np.zeros(2))
        same.append(np.array_equal(a.state.P, b.state.P))
        step = a.batch.last_step
        assert step is not None
        if step.feedback_used is not None and not step.feedback_used.all():
            left_out.append((k, step))
    assert b.summary()["jumps_rejected"] + b.summary()["joints_gated"] == 0
    return left_out, a, b, same


@pytest.mark.parametrize("kernel", ["structured", "reference"])
@pytest.mark.parametrize("readings", [SPIKE, RAMP], ids=["jump", "gate"])
def test_an_outlier_leaves_the_covariance_on_its_data_free_path(readings: dict, kernel: str) -> None:
    left_out, a, b, same = _left_out(readings, kernel=kernel)
    assert [k for k, _ in left_out] == [300]
    summary = a.summary()
    assert (summary["jumps_rejected"], summary["joints_gated"]) == ((1, 0) if readings is SPIKE else (0, 1))
    # The covariance does not depend on the data (an affine map, fixed noise): the same bits.
    assert all(same)
    # The mean is the update without the reading, from the step's own start, bit for bit.
    ctl = a.batch
    ((_, step),) = left_out
    assert step.feedback_used[0].tolist() == [True, False, True]
    predicted = predict_step(ctl.kernel, ctl.plan, step.initial_state, step.command)
    predicted, posterior = condition_step(ctl.kernel, ctl.plan, predicted, step.feedback, step.feedback_used)
    np.testing.assert_array_equal(step.state.x, finish_step(ctl.plan, predicted, posterior).x)
    assert np.max(np.abs(a.position - b.position)) < 0.05  # the hand did not follow it


def test_readings_left_out_in_a_cluster_condition_the_covariance_without_them() -> None:
    # A second reading left out within ``outlier_after_s`` (25 steps) of the first is not an
    # outlier: from then on the covariance is that of the rows read.
    readings = {**SPIKE, 310: (0, G(START)[0] + 9.0 * SD)}
    left_out, _, _, same = _left_out(readings)
    assert [k for k, _ in left_out] == [300, 310]
    assert all(same[:310]) and not same[310]
    # Apart by more than that, each is an outlier.
    readings = {**SPIKE, 330: (0, G(START)[0] + 9.0 * SD)}
    left_out, _, _, same = _left_out(readings)
    assert [k for k, _ in left_out] == [300, 330] and all(same)


def test_a_members_left_out_reading_keeps_one_shared_covariance() -> None:
    ctl = BatchedSSHC(PARAMS, size=3, features=feature_set(faults=FaultHandling(), stall=False, rest=False))
    ctl.reset(np.tile(START, (3, 1)))
    clean = _stream(200, 5)
    for k in range(200):
        fb = np.tile(clean[k], (3, 1))
        if k == 150:
            fb[1, 1] = SPIKE[300][1]  # member 1 only
        ctl.step(fb, np.zeros((3, 2)))
        assert ctl.state.P.shape[0] == 1, k  # never split into groups
    counts = ctl.feature_state("fault_handling").counts
    assert counts["jumps_rejected"].tolist() == [0, 1, 0]
    # Members 0 and 2 read the same data throughout; member 1 moved less at the spike.
    x = ctl.state.x
    np.testing.assert_allclose(x[0], x[2], rtol=1e-12, atol=1e-15)
    assert np.max(np.abs(x[1] - x[0])) < 0.05


def test_a_reading_left_out_for_good_conditions_the_covariance_on_the_rest() -> None:
    # A NaN (missing) reading is not sporadic: the covariance is that of the rows read.
    clean = _stream(300, 9)
    holed = clean.copy()
    holed[250, 1] = np.nan
    a, b = _faults_only(), _faults_only()
    for k in range(300):
        a.step(holed[k], np.zeros(2))
        b.step(clean[k], np.zeros(2))
        if k == 250:
            assert not np.array_equal(a.state.P, b.state.P)
            assert np.trace(a.state.P[0]) > np.trace(b.state.P[0])
