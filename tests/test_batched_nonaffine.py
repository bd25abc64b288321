"""The SSHC batched on a map that is not affine (the MPL's ROC tables) runs each member as alone.

A piecewise-linear map's Jacobian jumps at its breakpoints; the built-in Power Grasp table has one
at 0.5, where the release scenario's object stops the hand, so the members linearise on both
sides of it for the whole hold. Batched and looped runs must agree to rounding (1e-12) there.
"""

from __future__ import annotations

import numpy as np
import pytest

from sshc.controllers.batched import batched_controller
from sshc.controllers.integrator import IntegratorController
from sshc.controllers.inverse_feedback import InverseFeedbackController
from sshc.controllers.sshc import SSHController
from sshc.estimation.defaults import default_params
from sshc.features.sets import rest_features
from sshc.scenarios import hands
from sshc.scenarios.batched import batched_trajectories
from sshc.scenarios.simulate import simulate
from sshc.scenarios.tasks import mpl_task
from sshc.scenarios.trials import trial_seeds
from sshc.synergy.builtin import builtin_roc_tables

TOL = 1e-12
SD = 0.02
SEEDS = trial_seeds(5, 17, 4)
FIELDS = ("joint_command", "actual", "feedback", "position")
TASK = mpl_task(builtin_roc_tables(), ["Power Grasp", "Tip Grasp"])


def _controllers() -> dict[str, SSHController]:
    params = default_params(TASK.synergy, feedback_variance=SD**2)
    return {
        "default": SSHController(params),
        "rest model": SSHController(params, features=rest_features()),
        "filter alone": SSHController(params, features=()),
    }


def test_the_roc_map_is_piecewise_and_the_sshc_batches_on_it() -> None:
    g = TASK.synergy
    assert g.affine() is None
    for ctl in _controllers().values():
        batch = batched_controller(ctl, 3)
        assert batch is not None and batch.size == 3
    # The baselines known to batched_controller stay unbatched there.
    assert batched_controller(IntegratorController(g), 3) is None
    assert batched_controller(InverseFeedbackController(g), 3) is None


@pytest.mark.parametrize("name", ["default", "rest model", "filter alone"])
def test_batched_members_equal_their_single_runs_across_the_breakpoint(name: str) -> None:
    ctl = _controllers()[name]
    plant = TASK.plant(noise_sd=SD)
    scenario = hands.release(TASK, 0.5)
    batched = batched_trajectories(ctl, plant, scenario, SEEDS)
    assert batched is not None
    waypoint = 0.5  # the built-in Power Grasp table's middle waypoint
    assert waypoint in set(builtin_roc_tables()["Power Grasp"].waypoints)
    for seed, member in zip(SEEDS, batched, strict=True):
        alone = simulate(ctl, plant, scenario, np.random.default_rng(seed))
        # The run crosses the waypoint (there and back) and linearises on both of its sides.
        p1 = alone.position[:, 0]
        assert np.any(p1 < waypoint) and np.any(p1 > waypoint)
        assert np.count_nonzero(np.diff(np.sign(p1 - waypoint)) != 0) >= 2
        for field in FIELDS:
            np.testing.assert_allclose(getattr(member, field), getattr(alone, field), rtol=0, atol=TOL)


def test_batched_runs_on_the_roc_map_are_deterministic() -> None:
    ctl = _controllers()["default"]
    plant = TASK.plant(noise_sd=SD)
    scenario = hands.release(TASK, 0.5)
    first = batched_trajectories(ctl, plant, scenario, SEEDS[:2])
    again = batched_trajectories(ctl, plant, scenario, SEEDS[:2])
    assert first is not None and again is not None
    for a, b in zip(first, again, strict=True):
        for field in FIELDS:
            assert np.array_equal(getattr(a, field), getattr(b, field))
