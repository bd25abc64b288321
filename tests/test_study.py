"""The pieces every study shares: controllers by name, trial sets, the metrics table, the fault tasks."""

from __future__ import annotations

import numpy as np
import pytest

from sshc.controllers.integrator import IntegratorController
from sshc.controllers.inverse_feedback import InverseFeedbackController
from sshc.controllers.sshc import SSHController
from sshc.estimation.defaults import default_params
from sshc.estimation.model import SSHCParams
from sshc.plants.kinematic import paper_hand
from sshc.scenarios import paper
from sshc.scenarios.fault_study import FaultConfig
from sshc.scenarios.fault_tasks import paper_fault_task
from sshc.scenarios.faults import FAULTS
from sshc.scenarios.simulate import Trajectory, closed_loop, simulate
from sshc.scenarios.study import (
    CONTROLLERS,
    make_controller,
    metrics_table,
    release_trial_set,
    renamed,
)
from sshc.scenarios.trials import run_trials, summarise, trial_seeds, worst_of
from sshc.synergy.linear import paper_synergy


def _params(adaptive: bool) -> SSHCParams:
    return default_params(paper_synergy(), feedback_variance=0.3, q_p_scale=1e-3 if adaptive else 3e-4)


def test_make_controller_builds_every_study_controller_and_names_a_wrong_one() -> None:
    g = paper_synergy()
    built = {name: make_controller(name, g, params=_params, cutoff_hz=1.0) for name in CONTROLLERS}
    assert isinstance(built["sshc"], SSHController) and isinstance(built["sshc_adaptive"], SSHController)
    assert isinstance(built["integrator"], IntegratorController)
    assert isinstance(built["inverse_feedback"], InverseFeedbackController)
    with pytest.raises(ValueError, match="'pid'"):
        make_controller("pid", g, params=_params)


def test_metrics_table_turns_controllers_by_scenario_into_scenarios_by_controller() -> None:
    per = {"a": {"s1": {"m": 1.0}, "s2": {"m": 2.0}}, "b": {"s1": {"m": 3.0}, "s2": {"m": 4.0}}}
    assert metrics_table(per) == {
        "s1": {"a": {"m": 1.0}, "b": {"m": 3.0}},
        "s2": {"a": {"m": 2.0}, "b": {"m": 4.0}},
    }
    assert metrics_table({}) == {}


def test_renamed_keeps_the_spread_and_the_count_of_missing_trials() -> None:
    summary = {"fraction": 0.5, "fraction_sd": 0.1, "fraction_missing": 0.0, "other": 1.0}
    assert renamed(summary, {"fraction": "kept"}) == {"kept": 0.5, "kept_sd": 0.1, "kept_missing": 0.0}


def test_release_trial_set_is_the_loop_over_hold_times() -> None:
    controller, plant = IntegratorController(paper_synergy()), paper_hand()
    holds = (0.5, 1.0)

    def metric(traj: Trajectory, hold: float) -> dict[str, float]:
        return {f"latency_s_T{hold:g}": paper.release_latency(traj, hold)}

    def seeds(i: int) -> list[list[int]]:
        return trial_seeds(3, 2, 2, i)

    got = release_trial_set(controller, plant, holds, paper.release, metric, seeds)
    expected: dict[str, float] = {}
    for i, hold in enumerate(holds):
        expected |= summarise(
            run_trials(controller, plant, paper.release(hold), lambda t, h=hold: metric(t, h), seeds(i))
        )
    expected["latency_s"] = worst_of(expected, ["latency_s_T0.5", "latency_s_T1"])
    assert got == expected


def test_closed_loop_is_what_simulate_records() -> None:
    controller, plant, scenario = SSHController(_params(False)), paper_hand(), paper.free()
    traj = simulate(controller, plant, scenario, np.random.default_rng(4))
    out = closed_loop(controller, plant, scenario.commands, scenario.start_position, np.random.default_rng(4))
    for key, value in out.items():
        np.testing.assert_array_equal(value, getattr(traj, key))


def test_fault_config_takes_the_task_defaults_unless_given() -> None:
    task = paper_fault_task()
    assert FaultConfig().resolved(task) == (np.sqrt(0.3), task.q_p_scale)
    assert FaultConfig(noise_sd=0.1, q_p_scale=1e-3).resolved(task) == (0.1, 1e-3)
    assert [s.name for s in task.specs] == [f.name for f in FAULTS]
    with pytest.raises(ValueError, match="hold_duration"):
        FaultConfig(hold_duration=0.0)
