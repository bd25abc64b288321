"""One member's stall restart (Python floats, evidence reduced for the run) is the batch form's.

A single controller keeps its stall tracks' directions and free course as Python floats, moves the
free course on in the restart hook when nothing begins or ends, and gathers the feedback of an
affine map to be reduced for the whole run; a batch keeps arrays and locates every sample at once.
Each shortcut must give the batch form's numbers bit for bit.
"""

from __future__ import annotations

import numpy as np
import pytest

from sshc.controllers.sshc import SSHController
from sshc.estimation.defaults import default_params
from sshc.estimation.plan import filter_plan
from sshc.features.evidence import FeedbackPositions, reduced_evidence, reduced_positions
from sshc.features.sets import default_features, rest_features
from sshc.features.stall import (
    StallRestart,
    StallState,
    advance_tracks,
    initial_tracks,
    settled_tracks,
    stall_grids,
    stall_quantile,
)
from sshc.features.stall_tracks import (
    Unreduced,
    free_course,
    gathered,
    moved_on_lanes,
    stall_quantiles,
    with_arrays,
    with_lanes,
)
from sshc.synergy.base import Box
from sshc.synergy.linear import LinearSynergy, paper_synergy


def _grasps(m: int, steps: int, seed: int) -> np.ndarray:
    """Commands that close, hold, reverse and rest per coordinate, with noise on their speed."""
    rng = np.random.default_rng(seed)
    t = np.arange(steps)
    command = np.stack([0.8 * np.sign(np.sin(2 * np.pi * t / (70 + 23 * i))) for i in range(m)], axis=1)
    command[(t // 90) % 4 == 3] = 0.0
    return command * (1.0 + 0.1 * rng.standard_normal(command.shape))


def _batch_form(ctl: SSHController) -> None:
    """Put the controller's stall state in the batch form: arrays, every sample located at once."""
    k = ctl.feature_names.index("stall_restart")
    state = ctl.batch._feature_states[k]
    assert isinstance(state, StallState) and state.lanes is not None
    ctl.batch._feature_states[k] = state._replace(
        lanes=None, reduction=None, tracks=with_arrays(state.tracks)
    )


def _run(ctl: SSHController, synergy, command, stop, sd, seed, drop):
    """Outputs, means, covariances and stall posteriors of a closed loop on a hand that stops at
    ``stop`` (feedback lost with probability ``drop``)."""
    rng = np.random.default_rng(seed)
    box = synergy.control_box
    p = box.clip(np.zeros(synergy.n_controls))
    out = []
    for k in range(command.shape[0]):
        p = np.minimum(box.clip(p + 0.02 * command[k]), stop)
        feedback = synergy(p) + sd * rng.standard_normal(synergy.n_joints)
        feedback[rng.random(synergy.n_joints) < drop] = np.nan
        out.append(ctl.step(feedback, command[k]))
        if k % 97 == 0:
            ctl.settle()  # the deferred work done early, as a loop's idle time does it
    stall = ctl.feature_state("stall_restart")
    return np.array(out), ctl.state.x.copy(), ctl.state.P.copy(), stall.tracks, ctl.summary()


def _random_affine(seed: int) -> LinearSynergy:
    rng = np.random.default_rng(seed)
    return LinearSynergy(
        rng.normal(scale=0.3, size=4),
        rng.normal(scale=0.5, size=(4, 2)),
        Box.uniform(2, -1.0, 1.0),
        Box.uniform(4, -3.0, 3.0),
    )


@pytest.mark.parametrize(
    ("hand", "features", "drop"),
    [
        ("paper", "stall", 0.0),
        ("paper", "default", 0.1),
        ("paper", "rest", 0.1),
        ("affine", "default", 0.05),
    ],
)
def test_one_members_stall_restart_is_the_batch_forms_bit_for_bit(
    hand: str, features: str, drop: float
) -> None:
    synergy = paper_synergy() if hand == "paper" else _random_affine(3)
    params = default_params(synergy, feedback_variance=0.3 if hand == "paper" else 0.05)
    chosen = {"stall": (StallRestart(),), "default": default_features(), "rest": rest_features()}[features]
    command = _grasps(synergy.n_controls, 700, seed=4)
    stop = np.array([0.4, -0.3]) if hand == "paper" else np.array([0.5, 0.6])
    sd = 0.4 if hand == "paper" else 0.2
    one, batch = SSHController(params, features=chosen), SSHController(params, features=chosen)
    _batch_form(batch)
    got, want = (_run(c, synergy, command, stop, sd, 9, drop) for c in (one, batch))
    for a, b in zip(got[:3], want[:3], strict=True):
        assert np.array_equal(a, b)
        assert np.array_equal(np.signbit(a), np.signbit(b))
    for a, b in zip(got[3].log_likelihood, want[3].log_likelihood, strict=True):
        assert np.array_equal(a, b)
    assert np.array_equal(free_course(got[3]), free_course(want[3]))
    assert np.array_equal(got[3].direction, want[3].direction)
    assert got[4] == want[4] and got[4]["stall_restarts"] > 0  # some reversals restarted


def test_one_members_free_course_on_lanes_is_the_arrays() -> None:
    box = paper_synergy().control_box
    grids = stall_grids(box, 0.002)
    rng = np.random.default_rng(21)
    lower, upper = box.lower.tolist(), box.upper.tolist()
    for _ in range(300):
        tracks = initial_tracks(grids, 2, 3)
        direction = rng.choice([-1.0, 0.0, 1.0], size=(2, 2))
        free = np.clip(rng.uniform(-1.2, 1.2, size=(2, 4, 2)), box.lower, box.upper)
        free[rng.random((2, 4, 2)) < 0.2] = 0.0
        tracks = tracks._replace(direction=direction, free=free)
        command = np.where(direction != 0.0, rng.normal(0.0, 50.0, (2, 2)), 0.0)  # some hit the box
        command[rng.random((2, 2)) < 0.2] = -0.0
        both = advance_tracks(grids, tracks, np.zeros((2, 2)), command, box, 0.01)  # the batch's arrays
        lanes = with_lanes(tracks._replace(direction=direction[1:], free=free[1:])).free
        moved = np.array(
            moved_on_lanes(lanes, direction[1].tolist(), command[1].tolist(), lower, upper, 0.01)
        )
        assert np.array_equal(moved, both.free[1]) and np.array_equal(
            np.signbit(moved), np.signbit(both.free[1])
        )


def test_a_run_reduced_together_is_the_samples_located_one_by_one() -> None:
    params = default_params(_random_affine(5), feedback_variance=0.05)
    plan = filter_plan(params)
    red = plan.reduction(0)
    assert red is not None
    box = params.synergy.control_box
    grids = stall_grids(box, 0.002)
    rng = np.random.default_rng(22)
    start = np.array([[-0.6, 0.7]])
    begun = advance_tracks(grids, initial_tracks(grids, 1, 3), start, np.array([[1.0, -1.0]]), box, 0.02)
    deferred, located = with_lanes(begun), begun
    for k in range(37):  # one full run and a part
        feedback = rng.normal(0.0, 1.0, (1, 4))
        if k == 20:  # a sample of other rows in the run: its own covariance
            cov = np.diag(rng.uniform(0.01, 0.1, 2))[None]
            sample = FeedbackPositions(rng.normal(0.0, 0.5, (1, 2)), np.linalg.inv(cov), cov)
            deferred, located = gathered(grids, deferred, sample), gathered(grids, located, sample)
        else:
            deferred = gathered(grids, deferred, Unreduced(red, feedback.tolist()))
            alone = reduced_evidence(red, feedback)
            # the covariance copied: each sample formed on its own, as the batch form stacks them
            located = gathered(grids, located, alone._replace(covariance=alone.covariance.copy()))
        command = np.array([[0.7, -0.4]])
        deferred = advance_tracks(grids, deferred, start, command, box, 0.02)
        located = advance_tracks(grids, located, start, command, box, 0.02)
    a, b = settled_tracks(grids, deferred), settled_tracks(grids, located)
    for x, y in zip(a.log_likelihood, b.log_likelihood, strict=True):
        assert np.array_equal(x, y) and np.isfinite(x).any()
    assert np.array_equal(free_course(a), b.free)
    stacked = rng.normal(0.0, 1.0, (9, 1, 4))
    together = reduced_positions(red, stacked)
    for k in range(9):
        assert np.array_equal(together[k], reduced_positions(red, stacked[k]))


def test_quantiles_from_one_distribution_are_each_quantile() -> None:
    grid = np.linspace(-1.0, 1.0, 1001)
    rng = np.random.default_rng(23)
    for _ in range(50):
        ll = -0.5 * ((grid - rng.uniform(-1, 1, (2, 1))) / rng.uniform(0.01, 0.5, (2, 1))) ** 2
        ll[:, : rng.integers(0, 500)] = -np.inf
        direction = rng.choice([-1.0, 1.0], size=2)
        qs = (0.2, 0.5)
        together = stall_quantiles(grid, ll, direction, qs)
        for q, got in zip(qs, together, strict=True):
            want = stall_quantile(grid, ll, direction, q)
            assert np.array_equal(got, want)
            for b in range(2):  # one member's shortcut is the batch's selection
                assert np.array_equal(
                    stall_quantile(grid, ll[b : b + 1], direction[b : b + 1], q), want[b : b + 1]
                )
