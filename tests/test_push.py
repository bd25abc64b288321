"""The displacement test at rest (sshc.features.push) in the SSHC."""

from __future__ import annotations

import numpy as np
import pytest

from sshc.controllers.sshc import SSHController, feature_set
from sshc.estimation.defaults import default_params
from sshc.features.base import Feature
from sshc.features.evidence import feedback_positions
from sshc.features.push import (
    PushRestart,
    PushTracks,
    initial_push_tracks,
    measured_noise_scale,
    push_restart,
)
from sshc.plants.kinematic import paper_hand
from sshc.scenarios import paper
from sshc.scenarios.simulate import simulate
from sshc.synergy.linear import paper_synergy

NOISE_SD = float(np.sqrt(0.3))


def _controller(*features: Feature) -> SSHController:
    params = default_params(paper_synergy(), feedback_variance=NOISE_SD**2)
    return SSHController(params, features=features)


def _tracks(ctl: SSHController) -> PushTracks:
    return ctl.feature_state("push_restart")


def test_settings_are_checked_by_name() -> None:
    with pytest.raises(ValueError, match="threshold"):
        PushRestart(threshold=0.0)
    with pytest.raises(ValueError, match="window"):
        PushRestart(window=0)
    with pytest.raises(ValueError, match="min_samples"):
        PushRestart(min_samples=70, window=60)


def test_the_noise_is_measured_from_second_differences() -> None:
    # 300 squared second differences (100 samples x 3 joints): the median's relative sd is about
    # 1.5 / sqrt(300) = 9 %; 30 % is over three of them.
    rng = np.random.default_rng(3)
    settings = PushRestart()
    tracks = initial_push_tracks(settings, 1, 2, 3)
    g = paper_synergy()
    p = np.array([[0.5, 0.0]])
    jac = g.weights[None]
    r_f = np.eye(3)[None] * 0.3
    for sd in (0.1, 0.548):
        tracks = initial_push_tracks(settings, 1, 2, 3)
        for _ in range(110):
            y = g(p[0]) + rng.normal(0.0, sd, 3)
            seen = feedback_positions(p, jac, (y - g(p[0]))[None], r_f)
            tracks, _, _ = push_restart(
                settings, tracks, p, seen, y[None], np.ones((1, 2)), r_f, g.control_box
            )
        assert measured_noise_scale(tracks, r_f)[0] == pytest.approx(sd**2 / 0.3, rel=0.3)


def test_noise_free_a_held_displacement_restarts_the_estimate_there() -> None:
    ctl = _controller(PushRestart())
    start = paper.HALF_CLOSED
    ctl.reset(start)
    g = paper_synergy()
    moved = start + np.array([0.0, -0.3])  # the along push: the middle finger 0.3 more open
    zero = np.zeros(2)
    for _ in range(40):  # at rest where the hand is: nothing to find
        ctl.step(g(start), zero)
    np.testing.assert_allclose(ctl.state.x[0, :2], start, atol=1e-3)
    for _ in range(25):  # held at the new posture: the measured noise is nil, the test certain
        ctl.step(g(moved), zero)
    np.testing.assert_allclose(ctl.state.x[0, :2], moved, atol=0.02)


def test_with_a_command_the_test_is_off() -> None:
    plain, tested = _controller(), _controller(PushRestart())
    scenario = paper.free()
    a = simulate(plain, paper_hand(), scenario, np.random.default_rng(1))
    b = simulate(tested, paper_hand(), scenario, np.random.default_rng(1))
    moving = np.any(scenario.commands != 0.0, axis=1)
    first_rest = int(np.argmax(~moving[np.argmax(moving) :])) + int(np.argmax(moving))
    # Identical until the command has been zero for `settle` samples after the motion.
    np.testing.assert_array_equal(a.joint_command[:first_rest], b.joint_command[:first_rest])


def test_noise_free_along_keeps_the_push_and_noise_alone_rarely_moves_the_hand() -> None:
    ctl = _controller(PushRestart())
    quiet = paper_hand(noise_sd=0.0)
    traj = simulate(ctl, quiet, paper.along(), np.random.default_rng(0))
    end = traj.actual[-1]
    assert end[0] == pytest.approx(paper.push_direction_along()[0] * paper.PUSH_SIZE + 0.6, abs=0.02)
    # Under the paper's noise and no push, count the restarts over 10 s holds of 10 seeds.
    restarts = 0
    for seed in range(10):
        ctl.reset(paper.HALF_CLOSED)
        plant = paper_hand()
        y = plant.reset(seed=seed, posture=paper_synergy()(paper.HALF_CLOSED))
        references = []
        for _ in range(500):
            y = plant.step(ctl.step(y, np.zeros(2)))
            references.append(_tracks(ctl).reference[0].copy())
        # The reference is set once when the rest has settled, and again at every restart.
        changes = np.any(np.diff(np.array(references), axis=0) != 0.0, axis=1)
        restarts += int(changes.sum()) - 1
    # Measured 13 in these 100 s (about 1.3 per 10 s hold); for a Poisson count of mean 13, more
    # than 25 has probability below 0.002.
    assert restarts <= 25


def test_missing_and_held_readings_are_left_out_of_the_noise_estimate() -> None:
    # Joint 2 is held at its last value (a repeated reading gives second differences of exactly
    # zero) and every reading is lost (NaN) with probability 0.1. Counting the zeros would put a
    # third of the differences at 0 and the median near chi-square's 25 % point, a fifth of the
    # truth. Left out, about 580 differences of joints 0 and 1 remain in a 400-sample window;
    # over 100 seeds a 110-sample window's estimate had a relative sd of 23 %, so this one's is
    # about 11 %, and 35 % is over three of them.
    rng = np.random.default_rng(8)
    settings = PushRestart(noise_window=400)
    g = paper_synergy()
    p = np.array([[0.5, 0.0]])
    r_f = np.eye(3)[None] * 0.3
    sd = 0.548
    tracks = initial_push_tracks(settings, 1, 2, 3)
    held = g(p[0])[2] + 0.1
    for _ in range(410):
        y = g(p[0]) + rng.normal(0.0, sd, 3)
        y[2] = held
        y[rng.random(3) < 0.1] = np.nan
        valid = np.isfinite(y)
        residual = np.where(valid, y - g(p[0]), 0.0)
        jac = np.where(valid[:, None], g.weights, 0.0)[None]
        seen = feedback_positions(p, jac, residual[None], r_f)
        tracks, _, _ = push_restart(settings, tracks, p, seen, y[None], np.ones((1, 2)), r_f, g.control_box)
    assert measured_noise_scale(tracks, r_f)[0] == pytest.approx(sd**2 / 0.3, rel=0.35)


def test_noise_free_the_measured_noise_is_the_floor_and_too_few_samples_give_one() -> None:
    settings = PushRestart()
    g = paper_synergy()
    p = np.array([[0.5, 0.0]])
    r_f = np.eye(3)[None] * 0.3
    tracks = initial_push_tracks(settings, 1, 2, 3)
    y = g(p[0])[None]
    seen = feedback_positions(p, g.weights[None], np.zeros((1, 3)), r_f)
    scales = []
    for _ in range(40):
        tracks, _, _ = push_restart(settings, tracks, p, seen, y, np.ones((1, 2)), r_f, g.control_box)
        scales.append(measured_noise_scale(tracks, r_f)[0])
    assert scales[0] == 1.0 and tracks.filled[0] == 38  # two samples before the first difference
    assert scales[-1] == 1e-6  # every difference is exactly zero: none is noise


def test_with_the_displacement_test_a_stuck_sensor_does_not_make_the_noise_look_smaller() -> None:
    # At rest under the paper's noise with joint 1's reading frozen (the stuck-sensor check is off
    # by default, so the filter still reads it) and 20 % of readings lost: the noise is measured
    # from the other joints' live readings alone (about 410 differences of a 400-sample window).
    # Over 30 seeds the scale measured 0.99 +- 0.10 (0.84-1.21), so 30 % is three sd; counting the
    # frozen joint's zeros would put it near 0.25.
    params = default_params(paper_synergy(), feedback_variance=NOISE_SD**2)
    ctl = SSHController(params, features=feature_set(push=PushRestart(noise_window=400), rest=False))
    assert ctl.feature_names == ("fault_handling", "stall_restart", "push_restart")
    start = paper.HALF_CLOSED
    ctl.reset(start)
    g = paper_synergy()
    rng = np.random.default_rng(12)
    frozen = g(start)[1] + 0.05
    for _ in range(420):
        y = g(start) + rng.normal(0.0, NOISE_SD, 3)
        y[1] = frozen
        y[rng.random(3) < 0.2] = np.nan
        out = ctl.step(y, np.zeros(2))
        assert np.all(np.isfinite(out))
    assert ctl.summary()["feedback_missing"] > 0
    scale = measured_noise_scale(_tracks(ctl), ctl.params.r_f[None])[0]
    assert scale == pytest.approx(1.0, rel=0.3)
