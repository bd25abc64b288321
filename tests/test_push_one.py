"""One member's push test on Python numbers (sshc.features.push_state) against the batched form."""

from __future__ import annotations

import copy
from collections.abc import Callable

import numpy as np
import pytest

import sshc.features.push as push
import sshc.features.push_state as push_state
from sshc.features.evidence import FeedbackPositions, feedback_positions
from sshc.features.push import (
    PushRestart,
    PushTracks,
    initial_push_tracks,
    measured_noise_scale,
    push_restart,
)
from sshc.features.push_state import as_tracks, one_member
from sshc.synergy.linear import paper_synergy


def _inputs(seed: int, steps: int) -> tuple[np.ndarray, np.ndarray]:
    """Feedback (T, 3) and commands (T, 2): rests with pushes, bursts of command, lost (NaN) and
    held readings."""
    rng = np.random.default_rng(seed)
    g = paper_synergy()
    feedback = g(np.array([0.5, 0.0])) + rng.normal(0.0, 0.5, (steps, 3))
    for start in range(120, steps, 250):
        feedback[start : start + 60, int(rng.integers(3))] += 2.5
    feedback[rng.random((steps, 3)) < 0.08] = np.nan
    for k in np.flatnonzero(rng.random(steps) < 0.05):
        feedback[k, 1] = feedback[k - 1, 1]
    command = np.zeros((steps, 2))
    command[(np.arange(steps) % 400) < 30, 0] = 0.4
    return feedback, command


def _located(p: np.ndarray, y: np.ndarray) -> FeedbackPositions:
    g = paper_synergy()
    valid = np.isfinite(y)
    residual = np.where(valid, y - np.array([g(row) for row in p]), 0.0)
    jac = np.where(valid[:, :, None], g.weights[None], 0.0)
    return feedback_positions(p, jac, residual, np.eye(3)[None].repeat(p.shape[0], axis=0) * 0.25)


def _locate(p: np.ndarray, y: np.ndarray) -> Callable[[], tuple[list[float], np.ndarray]]:
    """What ``_tested_one`` asks for: one member's :func:`_located` as Python floats."""
    found = _located(p, y)
    return lambda: (found.positions.tolist()[0], found.information)


@pytest.mark.parametrize(
    "settings",
    [PushRestart(noise_window=30, threshold=8.0), PushRestart(noise_window=12, min_samples=3, window=20)],
)
def test_one_member_decides_as_a_member_of_a_batch_bit_for_bit(settings: PushRestart) -> None:
    # The same inputs to one member (the one-member form) and to member 0 of a batch of two (the
    # batched form); member 1 sees other inputs. Every field of the tracks, the positions and the
    # restarts are the same bits.
    g = paper_synergy()
    feedback, command = _inputs(4, 900)
    other, _ = _inputs(5, 900)
    r_f = 0.25 * np.eye(3)[None]
    one = initial_push_tracks(settings, 1, 2, 3)
    both = initial_push_tracks(settings, 2, 2, 3)
    p_one = np.array([[0.5, 0.0]])
    p_both = np.array([[0.5, 0.0], [0.5, 0.0]])
    restarts = 0
    for k in range(900):
        y_one = feedback[k][None]
        y_both = np.stack([feedback[k], other[k]])
        c_both = np.stack([command[k], command[k]])
        one, p_one, fired_one = push_restart(
            settings, one, p_one, _located(p_one, y_one), y_one, command[k][None], r_f, g.control_box
        )
        both, p_both, fired_both = push_restart(
            settings, both, p_both, _located(p_both, y_both), y_both, c_both, r_f, g.control_box
        )
        assert fired_one[0] == fired_both[0], k
        restarts += int(fired_one[0])
        assert np.array_equal(p_one[0], p_both[0]), k
        for field in ("rest", "reference", "positions", "n_positions", "feedback", "seen"):
            a, b = getattr(one, field)[0], getattr(both, field)[0]
            assert np.array_equal(a, b, equal_nan=True), (k, field)
    assert restarts > 0  # the pushes were found


_FIELDS = ("rest", "reference", "positions", "n_positions", "feedback", "seen", "restarts")


def _same(a: PushTracks, b: PushTracks) -> bool:
    """Every field of two tracks the same bits."""
    arrays = all(np.array_equal(getattr(a, f), getattr(b, f), equal_nan=True) for f in _FIELDS)
    if a.bound is None or b.bound is None:
        return arrays and a.ordered == b.ordered and a.bound is b.bound
    return arrays and a.ordered == b.ordered and a.bound[:-1] == b.bound[:-1]  # [-1]: the matrix


def _run(steps: int) -> tuple[np.ndarray, list[PushTracks]]:
    from sshc.controllers.sshc import SSHController
    from sshc.estimation.defaults import default_params
    from sshc.features.sets import push_features

    ctl = SSHController(default_params(paper_synergy(), feedback_variance=0.25), features=push_features())
    feedback, command = _inputs(6, steps)
    out = np.array([ctl.step(feedback[k], command[k]) for k in range(steps)])
    return out, [ctl.feature_state("push_restart")]


def test_a_log_started_again_changes_no_output(monkeypatch: pytest.MonkeyPatch) -> None:
    # The windows' logs start again from their windows every LOG_LIMIT entries; at a limit just
    # above the windows the outputs are those of the default limit.
    want, (tracks,) = _run(700)
    monkeypatch.setattr(push, "LOG_LIMIT", 104)
    monkeypatch.setattr(push_state, "LOG_LIMIT", 104)
    got, (again,) = _run(700)
    assert np.array_equal(want, got)
    assert _same(tracks, again)


def test_an_older_state_stepped_again_is_unchanged_by_its_successors() -> None:
    # A state is never changed by the steps taken from it: stepped from twice (the second time
    # after a different step), it gives the same tracks both times.
    settings = PushRestart(noise_window=30)
    g = paper_synergy()
    feedback, _ = _inputs(7, 300)
    r_f = 0.25 * np.eye(3)[None]
    p = np.array([[0.5, 0.0]])
    one = one_member(initial_push_tracks(settings, 1, 2, 3))
    saved = one
    pristine = saved
    for k in range(299):
        if k == 200:
            saved = one  # at rest, testing, its window sorted (its successors update it in place)
            pristine = copy.deepcopy(one)  # the same values in logs of its own
        y = feedback[k][None]
        one, _ = push._tested_one(
            settings, one, p, _locate(p, y), tuple(y[0].tolist()), [0.0, 0.0], r_f, g.control_box
        )
    y = feedback[299][None]
    args = (p, _locate(p, y), tuple(y[0].tolist()), [0.0, 0.0], r_f, g.control_box)
    first, _ = push._tested_one(settings, saved, *args)
    moved = y + 1.0
    other = (p, _locate(p, moved), tuple(moved[0].tolist()), [0.0, 0.0], r_f, g.control_box)
    push._tested_one(settings, saved, *other)
    second, _ = push._tested_one(settings, saved, *args)
    a, b = as_tracks(first, 60, 32), as_tracks(second, 60, 32)
    assert _same(a, b)
    assert _same(as_tracks(one_member(a), 60, 32), a)  # the two forms convert exactly
    # ... and what it gives is what it gave before any successor touched its sorted values.
    assert saved.ordered != pristine.ordered  # updated in place by its successor
    expected, _ = push._tested_one(settings, copy.deepcopy(pristine), *args)
    assert _same(a, as_tracks(expected, 60, 32))
    stale, kept = as_tracks(saved, 60, 32), as_tracks(pristine, 60, 32)
    assert stale.ordered is None and kept.ordered is not None  # converted: the median from arrays
    assert measured_noise_scale(stale, r_f)[0] == measured_noise_scale(kept, r_f)[0]
