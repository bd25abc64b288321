"""Stall posteriors and the restart on reversal (sshc.estimation.stall) in the SSHC."""

from __future__ import annotations

import numpy as np
import pytest

from sshc.controllers.sshc import SSHController
from sshc.estimation.defaults import default_params
from sshc.estimation.stall import (
    StallRestart,
    advance_tracks,
    initial_tracks,
    restart_on_reversal,
    stall_grids,
    stall_quantile,
)
from sshc.plants.kinematic import paper_hand
from sshc.scenarios import paper
from sshc.scenarios.simulate import Scenario, simulate
from sshc.synergy.base import Box
from sshc.synergy.linear import paper_synergy

NOISE_SD = float(np.sqrt(0.3))
CONTACT_P1 = 0.9  # the slot object stops index and thumb at p1 = 0.9


def _controllers() -> tuple[SSHController, SSHController]:
    params = default_params(paper_synergy(), feedback_variance=NOISE_SD**2)
    return SSHController(params), SSHController(params, stall=StallRestart())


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
    tracks = with_stall.restarts.stall
    assert tracks is not None and tracks.direction[0, 0] == 1.0


def test_free_motion_leaves_the_posterior_flat_ahead_of_the_hand() -> None:
    _, ctl = _controllers()
    simulate(ctl, paper_hand(noise_sd=0.0), paper.free(), np.random.default_rng(0))
    tracks = ctl.restarts.stall
    assert tracks is not None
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
    tracks = ctl.restarts.stall
    assert tracks is not None
    grid = stall_grids(paper_synergy().control_box, 0.002)[0]
    median = stall_quantile(grid, tracks.log_likelihood[0], tracks.direction[:, 0], 0.5)[0]
    assert median == pytest.approx(CONTACT_P1, abs=0.01)
    assert ctl.state.belief.x[0] > CONTACT_P1 + 0.05  # the filter alone has run past the object
    ctl.step(plant.actual, release.commands[reversal])
    x = ctl.state.belief.x
    assert x[0] < CONTACT_P1 + 0.01  # restarted at the contact, then opening
    # The stalled hand was not moving: p1's velocity slots restart from rest, the newest one
    # measuring the opening command.
    slots = x[2:].reshape(-1, 2)[:, 0]
    assert np.all(slots <= 0.0) and slots[-1] < 0.0
    assert (
        ctl.restarts.stall is not None and ctl.restarts.stall.direction[0, 0] == -1.0
    )  # a new track, opening


def test_restart_moves_only_estimates_past_the_quantile_either_way() -> None:
    box = Box(np.array([0.0]), np.array([1.0]))
    grids = stall_grids(box, 0.01)
    settings = StallRestart()
    for direction, start, contact, past, short in ((1.0, 0.2, 0.6, 0.8, 0.5), (-1.0, 0.9, 0.4, 0.2, 0.5)):
        start_at, moving = np.full((2, 1), start), np.full((2, 1), direction)
        tracks = advance_tracks(grids, initial_tracks(grids, 2, 3), start_at, moving, box, 0.02)
        peaked = -0.5 * ((grids[0] - contact) / 0.02) ** 2  # a posterior piled up at the contact
        tracks = tracks._replace(log_likelihood=(tracks.log_likelihood[0] + peaked,))
        p = np.array([[past], [short]])
        ended, moved, which = restart_on_reversal(settings, grids, tracks, p, np.full((2, 1), -direction))
        assert moved[0, 0] == pytest.approx(contact, abs=0.011)  # had run past the contact: restarted
        assert moved[1, 0] == short  # had not reached it: left alone
        assert which.tolist() == [[True], [False]]
        assert np.all(ended.direction == 0.0)


def test_release_latency_meets_the_target_over_twenty_trials() -> None:
    plain, ctl = _controllers()
    plant = paper_hand(noise_sd=NOISE_SD)
    for hold in (0.5, 2.0):
        ours, theirs, off = [], [], 0.0
        for seed in range(20):
            traj = simulate(ctl, plant, paper.release(hold), np.random.default_rng([7, seed]))
            ours.append(paper.release_latency(traj, hold))
            off += paper.released_before_reversal(traj, hold)
            base = simulate(plain, plant, paper.release(hold), np.random.default_rng([7, seed]))
            theirs.append(paper.release_latency(base, hold))
        # Measured means 0.12-0.20 s with a trial sd of at most 0.1 s: the standard error of a
        # 20-trial mean is 0.022 s, so 0.25 s lies more than 2 standard errors above.
        assert np.mean(ours) <= 0.25
        assert np.mean(ours) < np.mean(theirs) - 0.08
        assert off == 0.0  # the restart acts at the reversal only: the hand held the object
