"""Stall posteriors and the restart on reversal (sshc.features.stall) in the SSHC."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.typing import ArrayLike

from sshc._validate import FloatArray
from sshc.controllers.sshc import SSHController
from sshc.estimation.defaults import default_params
from sshc.estimation.plan import filter_plan
from sshc.features.stall import (
    StallRestart,
    StallTracks,
    advance_tracks,
    initial_tracks,
    restart_on_reversal,
    restarted_state,
    stall_grids,
    stall_quantile,
)
from sshc.features.stall_tracks import stall_quantiles
from sshc.plants.kinematic import paper_hand
from sshc.scenarios import paper
from sshc.scenarios.simulate import Scenario, simulate
from sshc.synergy.base import Box
from sshc.synergy.linear import paper_synergy

NOISE_SD = float(np.sqrt(0.3))
CONTACT_P1 = 0.9  # the slot object stops index and thumb at p1 = 0.9


def _controllers() -> tuple[SSHController, SSHController]:
    params = default_params(paper_synergy(), feedback_variance=NOISE_SD**2)
    return SSHController(params, features=()), SSHController(params, features=(StallRestart(),))


def _tracks(ctl: SSHController) -> StallTracks:
    return ctl.feature_state("stall_restart").tracks


def test_settings_are_checked_by_name() -> None:
    with pytest.raises(ValueError, match="restart_quantile"):
        StallRestart(restart_quantile=1.0)
    with pytest.raises(ValueError, match="grid_step"):
        StallRestart(grid_step=0.0)
    with pytest.raises(ValueError, match="finite control box"):
        stall_grids(Box(np.array([0.0]), np.array([np.inf])), 0.01)


def test_without_a_reversal_the_filter_runs_as_without_the_posteriors() -> None:
    plain, with_stall = _controllers()
    scenario = paper.free()  # a constant command: a track begins and never ends
    a = simulate(plain, paper_hand(), scenario, np.random.default_rng(4))
    b = simulate(with_stall, paper_hand(), scenario, np.random.default_rng(4))
    np.testing.assert_array_equal(a.joint_command, b.joint_command)
    assert _tracks(with_stall).direction[0, 0] == 1.0


def test_free_motion_leaves_the_posterior_flat_ahead_of_the_hand() -> None:
    _, ctl = _controllers()
    simulate(ctl, paper_hand(noise_sd=0.0), paper.free(), np.random.default_rng(0))
    tracks = _tracks(ctl)
    grid, ll = stall_grids(paper_synergy().control_box, 0.002)[0], tracks.log_likelihood[0][0]
    ahead = grid > tracks.free[0, -1, 0]
    assert np.ptp(ll[ahead]) == 0.0  # every contact the hand has not reached explains it alike


def test_a_stall_piles_the_posterior_up_at_the_contact_and_the_reversal_restarts_there() -> None:
    _, ctl = _controllers()
    release = paper.release(2.0)
    reversal = int(np.flatnonzero(release.commands[:, 0] < 0)[0])
    closing = Scenario("closing", release.commands[:reversal], release.start_position, release.contact)
    plant = paper_hand(noise_sd=0.0)
    simulate(ctl, plant, closing, np.random.default_rng(0))
    tracks = _tracks(ctl)
    grid = stall_grids(paper_synergy().control_box, 0.002)[0]
    median = stall_quantile(grid, tracks.log_likelihood[0], tracks.direction[:, 0], 0.5)[0]
    assert median == pytest.approx(CONTACT_P1, abs=0.01)
    assert ctl.state.x[0, 0] > CONTACT_P1 + 0.05  # the filter alone has run past the object
    ctl.step(plant.actual, release.commands[reversal])
    assert ctl.batch.last_step is not None
    assert ctl.batch.last_step.diagnostics["stall_restarts"].tolist() == [True]
    x = ctl.state.x[0]
    assert x[0] < CONTACT_P1 + 0.01  # restarted at the contact, then opening
    # The stalled hand was not moving: p1's velocity slots restart from rest, the newest one
    # measuring the opening command.
    slots = x[2:].reshape(-1, 2)[:, 0]
    assert np.all(slots <= 0.0) and slots[-1] < 0.0
    assert _tracks(ctl).direction[0, 0] == -1.0  # a new track, opening


def test_restart_moves_only_estimates_past_the_quantile_either_way() -> None:
    box = Box(np.array([0.0]), np.array([1.0]))
    grids = stall_grids(box, 0.01)
    settings = StallRestart()
    assert settings.restart_quantile < 0.5  # the default restarts short of the median
    for direction, start, contact, past, short in ((1.0, 0.2, 0.6, 0.8, 0.5), (-1.0, 0.9, 0.4, 0.2, 0.5)):
        start_at, moving = np.full((3, 1), start), np.full((3, 1), direction)
        tracks = advance_tracks(grids, initial_tracks(grids, 3, 3), start_at, moving, box, 0.02)
        peaked = -0.5 * ((grids[0] - contact) / 0.05) ** 2  # a posterior piled up at the contact
        tracks = tracks._replace(log_likelihood=(tracks.log_likelihood[0] + peaked,))
        dirs = tracks.direction[:, 0]
        at = stall_quantile(grids[0], tracks.log_likelihood[0], dirs, settings.restart_quantile)[0]
        median = stall_quantile(grids[0], tracks.log_likelihood[0], dirs, 0.5)[0]
        assert direction * (median - at) > 0.01  # the restart point lies behind the median
        between = (at + median) / 2.0  # past the restart point, short of the median
        p = np.array([[past], [short], [between]])
        ended, moved, which = restart_on_reversal(settings, grids, tracks, p, np.full((3, 1), -direction))
        assert moved[0, 0] == at  # had run past the median: restarted at the quantile
        assert moved[1, 0] == short  # had not reached the contact: left alone
        assert moved[2, 0] == between  # short of the median: left alone
        assert which.tolist() == [[True], [False], [False]]
        assert np.all(ended.direction == 0.0)
        # At the median the rule is the former one: restart there once past it.
        _, moved, which = restart_on_reversal(
            StallRestart(restart_quantile=0.5), grids, tracks, p, np.full((3, 1), -direction)
        )
        assert moved[0, 0] == median and which.tolist() == [[True], [False], [False]]


@pytest.mark.parametrize("default", [False, True], ids=["stall_alone", "default_controller"])
def test_release_latency_meets_the_target_over_twenty_trials(default: bool) -> None:
    # The stall restart alone, and in the default controller (fault handling, both restarts).
    plain, ctl = _controllers()
    if default:
        ctl = SSHController(plain.params)
    plant = paper_hand(noise_sd=NOISE_SD)
    for hold in (0.5, 2.0):
        ours, theirs, off = [], [], 0.0
        for seed in range(20):
            traj = simulate(ctl, plant, paper.release(hold), np.random.default_rng([7, seed]))
            ours.append(paper.release_latency(traj, hold))
            off += paper.released_before_reversal(traj, hold)
            base = simulate(plain, plant, paper.release(hold), np.random.default_rng([7, seed]))
            theirs.append(paper.release_latency(base, hold))
        # Measured means 0.12-0.20 s with a trial sd of at most 0.1 s (the default controller:
        # 0.13 and 0.18 s, sd 0.04 and 0.06 s): the standard error of a 20-trial mean is 0.022 s,
        # so 0.25 s lies more than 2 standard errors above.
        assert np.mean(ours) <= 0.25
        assert np.mean(ours) < np.mean(theirs) - 0.08
        assert off == 0.0  # the restart acts at the reversal only: the hand held the object


def test_restarted_state_moves_only_the_chosen_coordinates_and_stops_their_motion() -> None:
    params = default_params(paper_synergy(), feedback_variance=0.3)
    plan = filter_plan(params)
    rng = np.random.default_rng(0)
    x = rng.normal(size=(2, plan.n_state))
    commands = rng.normal(size=(2, plan.n_slots, plan.n_controls))
    p = np.array([[0.9, -0.1], [0.2, 0.3]])
    which = np.array([[True, False], [False, False]])
    got_x, got_commands = restarted_state(plan, x, commands, p, which)
    assert got_x[0, 0] == 0.9 and got_x[0, 1] == x[0, 1]
    slots, old = got_x[:, 2:].reshape(2, -1, 2), x[:, 2:].reshape(2, -1, 2)
    assert np.all(slots[0, :, 0] == 0.0) and np.all(got_commands[0, :, 0] == 0.0)
    np.testing.assert_array_equal(slots[0, :, 1], old[0, :, 1])
    np.testing.assert_array_equal(got_commands[0, :, 1], commands[0, :, 1])
    np.testing.assert_array_equal(got_x[1], x[1])  # nothing chosen: left as it was
    np.testing.assert_array_equal(got_commands[1], commands[1])
    assert got_x is not x and x[0, 0] != 0.9  # the inputs are not changed


class _Dropping:
    """A controller whose feedback loses each reading with probability ``rate`` (NaN)."""

    name = "dropping"

    def __init__(self, inner: SSHController, rate: float, seed: int) -> None:
        self.inner, self.rate, self.rng = inner, rate, np.random.default_rng(seed)
        self.synergy = inner.synergy

    def reset(self, position: ArrayLike | None = None) -> None:
        self.inner.reset(position)

    @property
    def position(self) -> FloatArray:
        return self.inner.position

    def step(self, feedback: ArrayLike, command: ArrayLike) -> FloatArray:
        fb = np.asarray(feedback, dtype=np.float64)
        return self.inner.step(np.where(self.rng.random(fb.shape) < self.rate, np.nan, fb), command)


def test_the_default_controller_restarts_at_the_contact_with_readings_missing() -> None:
    # The stall's evidence uses the rows the filter uses: a reading lost (NaN) is left out, not
    # taken as a joint at zero, so the posterior still piles up at the contact.
    params = default_params(paper_synergy(), feedback_variance=NOISE_SD**2)
    ctl = SSHController(params)
    assert ctl.feature_names == ("fault_handling", "stall_restart", "rest_hold")
    release = paper.release(2.0)
    reversal = int(np.flatnonzero(release.commands[:, 0] < 0)[0])
    closing = Scenario("closing", release.commands[:reversal], release.start_position, release.contact)
    plant = paper_hand(noise_sd=0.0)
    simulate(_Dropping(ctl, 0.2, seed=5), plant, closing, np.random.default_rng(0))
    assert ctl.summary()["feedback_missing"] > 0
    assert ctl.state.x[0, 0] > CONTACT_P1 + 0.05
    ctl.step(plant.actual, release.commands[reversal])
    assert ctl.batch.last_step is not None
    assert ctl.batch.last_step.diagnostics["stall_restarts"].tolist() == [True]
    assert ctl.state.x[0, 0] < CONTACT_P1 + 0.01


@pytest.mark.parametrize("value", [-0.1, 1.0, float("nan"), "0.5", True])
def test_no_stall_prior_is_checked(value: object) -> None:
    with pytest.raises(ValueError, match="no_stall_prior"):
        StallRestart(no_stall_prior=value)  # type: ignore[arg-type]


@pytest.mark.parametrize("up", [True, False])
def test_no_stall_prior_puts_its_mass_on_the_edge_ahead(up: bool) -> None:
    """A flat posterior over the A points ahead with prior mass pi on "no stop before the edge":
    the edge's posterior mass is pi + (1 - pi) / A, the rest (1 - pi) / A each, so a quantile q
    below 1 - pi is the point ceil(q A / (1 - pi)) - 1 points in from the start, and the median is
    the edge once pi >= 1/2."""
    grid = np.linspace(-1.0, 1.0, 201)
    start = 81  # the motion starts at grid[start]
    ahead = np.arange(grid.size) >= start if up else np.arange(grid.size) <= start
    ll = np.where(ahead, 0.0, -np.inf)[None]
    direction = np.array([1.0 if up else -1.0])
    a = int(ahead.sum())
    for prior in (0.2, 0.5, 0.7):
        q20, median = stall_quantiles(grid, ll, direction, (0.2, 0.5), prior)
        k = int(np.ceil(0.2 * a / (1.0 - prior) - 1e-12)) - 1
        ordered = grid[ahead] if up else grid[ahead][::-1]
        assert q20[0] == ordered[k]
        edge = grid[-1] if up else grid[0]
        if prior >= 0.5:
            assert median[0] == edge
        else:
            assert median[0] == ordered[int(np.ceil(0.5 * a / (1.0 - prior) - 1e-12)) - 1]
    # Without the prior: the uniform posterior's own quantiles, the same numbers as before.
    for q in (0.2, 0.5):
        assert (
            stall_quantiles(grid, ll, direction, (q,), 0.0)[0][0] == stall_quantile(grid, ll, direction, q)[0]
        )


def test_no_stall_prior_restarts_less_in_free_motion_at_encoder_noise() -> None:
    """Back and forth in free motion on the paper's hand at encoder noise (sd 0.02), legs of
    2.4 s that never reach the box: a prior of 1/2 on "no stop" restarts about half as often as
    the uniform prior (24 and 12 times on this build)."""
    params = default_params(paper_synergy(), feedback_variance=0.02**2)
    counts = []
    for prior in (0.0, 0.5):
        ctl = SSHController(params, features=(StallRestart(no_stall_prior=prior),))
        plant = paper_hand(noise_sd=0.02)
        feedback = plant.reset(seed=3)
        for k in range(2880):
            v = np.array([0.4, -0.32]) * (1.0 if (k // 120) % 2 == 0 else -1.0)
            feedback = plant.step(ctl.step(feedback, v))
        counts.append(ctl.summary()["stall_restarts"])
    assert counts[0] >= 15
    assert counts[1] <= 0.7 * counts[0]
