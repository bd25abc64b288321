"""Batched trials give the trajectories and metrics of looping over the seeds (to 1e-12).

Every controller of ``sshc reproduce`` on every scenario kind (short horizons): the batched hand
must reproduce the single hand bit for bit (same noise, same arithmetic), the batched controllers
the single ones to rounding.
"""

from __future__ import annotations

from functools import partial

import numpy as np
import pytest

from sshc.controllers.batched import batched_controller
from sshc.controllers.integrator import IntegratorController
from sshc.controllers.inverse_feedback import InverseFeedbackController
from sshc.controllers.sshc import SSHController
from sshc.estimation.defaults import default_params
from sshc.plants.batched import BatchedKinematicHand
from sshc.plants.kinematic import paper_hand
from sshc.scenarios import paper
from sshc.scenarios.batched import batched_trajectories, simulate_batched
from sshc.scenarios.oracle import ContactOracle
from sshc.scenarios.pushes import manifold_normal, without_push
from sshc.scenarios.reproduce import CONTROLLERS, ReproduceConfig, make_controllers
from sshc.scenarios.simulate import Scenario, simulate
from sshc.scenarios.trials import run_paired_push_trials, run_trials, trial_seeds
from sshc.synergy.limited import JointLimitedSynergy
from sshc.synergy.linear import paper_synergy

TOL = 1e-12
SEEDS = trial_seeds(3, 9, 3)


def _short(scenario: Scenario, steps: int) -> Scenario:
    return Scenario(
        scenario.name,
        scenario.commands[:steps],
        scenario.start_position,
        scenario.contact,
        scenario.pushes,
        scenario.dt,
    )


def _scenarios() -> dict[str, Scenario]:
    g = paper_synergy()
    return {
        "fig5": _short(paper.fig5(), 160),
        "release": paper.release(0.5),
        "along": _short(paper.along(), 130),
        "off": _short(paper.off(g), 130),
        "hold_noise": _short(paper.hold_noise(), 120),
        "free": _short(paper.free(), 120),
    }


def _assert_same(batched: object, single: object) -> None:
    for name, a, b in zip(single._fields, batched, single, strict=True):  # type: ignore[attr-defined]
        np.testing.assert_allclose(a, b, rtol=0, atol=TOL, err_msg=name)


def test_batched_hand_is_the_single_hand_bit_for_bit() -> None:
    rng = np.random.default_rng(5)
    hand = paper_hand(extra_delay=2)
    batch = BatchedKinematicHand(hand, 3)
    seeds = [[1, 2, t] for t in range(3)]
    feedback = batch.reset(seeds=seeds, posture=[0.8, 0.5, -0.6], n_steps=40)
    singles = [paper_hand(extra_delay=2) for _ in seeds]
    first = [
        h.reset(seed=np.random.default_rng(s), posture=[0.8, 0.5, -0.6])
        for h, s in zip(singles, seeds, strict=True)
    ]
    np.testing.assert_array_equal(feedback, np.stack(first))
    for k in range(60):  # past the announced 40 steps: more noise is drawn as needed
        if k == 10:
            mask = np.array([True, False, True])
            batch.hold((0, 2), batch.actual[:, [0, 2]] + 0.1, mask)
            for i in (0, 2):
                singles[i].hold((0, 2), singles[i].actual[[0, 2]] + 0.1)
        if k == 30:
            batch.release()
            for h in singles:
                h.release()
        command = rng.uniform(-1.2, 1.2, size=(3, 3))
        feedback = batch.step(command)
        for i, h in enumerate(singles):
            np.testing.assert_array_equal(feedback[i], h.step(command[i]))
            np.testing.assert_array_equal(batch.actual[i], h.actual)


@pytest.mark.parametrize("kind", ["fig5", "release", "along", "off", "hold_noise", "free"])
@pytest.mark.parametrize("name", CONTROLLERS)
def test_batched_trajectories_match_the_loop(name: str, kind: str) -> None:
    config = ReproduceConfig()
    controller = make_controllers(config)[name]
    scenario = _scenarios()[kind]
    plant = paper_hand(noise_sd=config.noise_sd)
    pushed = None
    seeds = list(SEEDS)
    if scenario.pushes:  # paired: the pushed runs and their references in one batch
        seeds = [*SEEDS, *SEEDS]
        pushed = np.arange(len(seeds)) < len(SEEDS)
    batch = batched_trajectories(controller, plant, scenario, seeds, pushed=pushed)
    assert batch is not None and len(batch) == len(seeds)
    for i, seed in enumerate(seeds):
        run = scenario if pushed is None or pushed[i] else without_push(scenario)
        _assert_same(batch[i], simulate(controller, plant, run, np.random.default_rng(seed)))


@pytest.mark.parametrize("name", CONTROLLERS)
def test_batched_metrics_match_the_loop(name: str) -> None:
    config = ReproduceConfig()
    g = paper_synergy()
    controller = make_controllers(config, cutoff_hz=0.5)[name]
    plant, quiet = paper_hand(noise_sd=config.noise_sd), paper_hand(noise_sd=0.0)
    cases = [
        (paper.release(0.5), partial(lambda t: {"latency": paper.release_latency(t, 0.5)})),
        (paper.free(), partial(paper.free_metrics, g=g)),
        (_short(paper.hold_noise(), 150), partial(paper.hold_noise_metrics, g=g)),
    ]
    for scenario, metric in cases:
        a = run_trials(controller, plant, scenario, metric, SEEDS)
        b = run_trials(controller, plant, scenario, metric, SEEDS, batched=False)
        for row_a, row_b in zip(a, b, strict=True):
            assert row_a.keys() == row_b.keys()
            np.testing.assert_allclose(list(row_a.values()), list(row_b.values()), rtol=0, atol=TOL)
    for hand in (plant, quiet):
        for scenario, direction in ((paper.along(), paper.push_direction_along()), (paper.off(g), None)):
            d = manifold_normal(g, paper.HALF_CLOSED) if direction is None else direction
            a = run_paired_push_trials(controller, hand, scenario, d, SEEDS[:2])
            b = run_paired_push_trials(controller, hand, scenario, d, SEEDS[:2], batched=False)
            for row_a, row_b in zip(a, b, strict=True):
                np.testing.assert_allclose(list(row_a.values()), list(row_b.values()), rtol=0, atol=TOL)


def test_unknown_controllers_and_plants_fall_back_to_the_loop() -> None:
    g = paper_synergy()

    class Unknown(IntegratorController):  # a subclass that does not say how to batch itself
        pass

    safe = Unknown(g)
    assert batched_controller(safe, 2) is None
    assert batched_trajectories(safe, paper_hand(), paper.free(), SEEDS) is None

    class OtherHand(type(paper_hand())):  # type: ignore[misc]
        pass

    other = OtherHand([1.0, 1.0, -1.0], [-1.0, -1.0, 1.0], paper_hand().joint_range)
    assert (
        batched_trajectories(make_controllers(ReproduceConfig())["integrator"], other, paper.free(), SEEDS)
        is None
    )
    rows = run_trials(
        safe, paper_hand(), _short(paper.free(), 20), lambda t: {"n": float(len(t.time))}, SEEDS
    )
    assert rows == [{"n": 20.0}] * 3
    # The baselines on other maps than a LinearSynergy stay unbatched; the SSHC batches itself on
    # any map (tests/test_batched_nonaffine.py).
    limited = JointLimitedSynergy(g)
    assert batched_controller(IntegratorController(limited), 2) is None
    assert batched_controller(InverseFeedbackController(limited), 2) is None
    assert batched_controller(SSHController(default_params(limited, feedback_variance=0.3)), 2) is not None
    ctl = batched_controller(make_controllers(ReproduceConfig())["integrator"], 3)
    assert ctl is not None
    with pytest.raises(ValueError, match="seeds"):
        simulate_batched(ctl, BatchedKinematicHand(paper_hand(), 2), paper.free(), SEEDS)


def test_batched_contact_oracle_matches_the_loop() -> None:
    """The oracle batches itself (its own ``batched_copies``); a subclass of it is not batched."""
    g = paper_synergy()
    oracle = ContactOracle(g, np.zeros(2), np.array([1.0, 0.0]), 0.9, dt=paper.DT)
    plant = paper_hand(noise_sd=ReproduceConfig().noise_sd)
    scenario = paper.release(0.5)
    batch = batched_trajectories(oracle, plant, scenario, list(SEEDS))
    assert batch is not None
    for i, seed in enumerate(SEEDS):
        _assert_same(batch[i], simulate(oracle, plant, scenario, np.random.default_rng(seed)))

    class Narrower(ContactOracle):
        pass

    narrower = Narrower(g, np.zeros(2), np.array([1.0, 0.0]), 0.5, dt=paper.DT)
    assert batched_trajectories(narrower, plant, scenario, list(SEEDS)) is None
