"""Grasp scenarios on the MuJoCo MPL-like hand: pinch then full grasp, pull, torque pushes, release."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from sshc.sim.experiments import run_all, run_one
from sshc.sim.runs import CONTROLLERS, GraspRun
from sshc.sim.scenarios import SCENARIOS, SimScenario, build_scenario
from sshc.sim.setups import HandSetup, SimConfig, mpl_setup
from sshc.sim.synergies import SeparatedRocSynergy, mpl_pinch_synergy
from sshc.synergy.roc import RocSynergy, read_roc_tables

mujoco = pytest.importorskip("mujoco")

Runs = dict[str, tuple[GraspRun, dict[str, float], SimScenario]]

DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data"
ROC = DATA / "mpl_gen3_roc.xml"
pytestmark = pytest.mark.skipif(not ROC.is_file(), reason="shared data (mpl_gen3_roc.xml) not available")


@pytest.fixture(scope="module")
def hand() -> HandSetup:
    return mpl_setup(ROC)


@pytest.fixture(scope="module")
def pinch_full(hand: HandSetup) -> Runs:
    config = SimConfig()
    return {name: run_one(hand, "pinch_full", name, config) for name in ("sshc", "integrator")}


def test_separated_table_is_the_closing_table_plus_a_scaled_finger_table() -> None:
    tables = read_roc_tables(ROC)
    g = SeparatedRocSynergy(tables["Power Grasp"], tables["Middle"], gain=3.0)
    closing, middle = RocSynergy(tables["Power Grasp"]), RocSynergy(tables["Middle"])
    step = 3.0 * (middle(np.ones(1)) - middle(np.zeros(1)))
    for x in np.linspace(0.0, 1.0, 23):
        for p2 in (-1.0, 0.0, 0.4):
            p = np.array([x, p2])
            np.testing.assert_allclose(g(p), closing(np.array([x])) + p2 * step, atol=1e-12)
            jac = g.jacobian(p)
            np.testing.assert_allclose(jac[:, 0], closing.jacobian(np.array([x]))[:, 0], atol=1e-12)
            np.testing.assert_allclose(jac[:, 1], step, atol=1e-12)
    batch = np.array([[0.2, 0.1], [0.9, -1.0]])
    np.testing.assert_allclose(g.evaluate_batch(batch), np.stack([g(b) for b in batch]), atol=1e-12)
    # The middle finger's share of the closed grasp can be undone by dimension 2.
    lim = mpl_pinch_synergy(tables)
    assert lim(np.array([1.0, -1.0]))[5] <= lim(np.zeros(2))[5]
    with pytest.raises(KeyError, match="not found"):
        mpl_pinch_synergy(tables, separating="No Such Table")


def test_scenarios_are_velocity_commands_only(hand: HandSetup) -> None:
    config = SimConfig()
    for name in SCENARIOS:
        sc = build_scenario(name, hand, config)
        assert sc.commands.shape[1] == 2 and np.isfinite(sc.commands).all()
        assert all(0 <= a < b <= sc.commands.shape[0] for a, b in sc.phases.values())
    with pytest.raises(ValueError, match="scenario"):
        build_scenario("nope", hand, config)


def test_pinch_with_index_and_thumb_then_full_grasp_with_three(pinch_full: Runs) -> None:
    met = pinch_full["sshc"][1]
    assert met["pinch_hold_contact_index"] > 0.9
    assert met["pinch_hold_contact_thumb"] > 0.9
    assert met["pinch_hold_contact_middle"] == 0.0
    for finger in ("index", "middle", "thumb"):
        assert met[f"full_hold_contact_{finger}"] > 0.9
    assert met["full_hold_contact_palm"] == 0.0
    # The middle finger meets the slot's step only after the pinch, when dimension 2 brings it in.
    run = pinch_full["sshc"][0]
    assert met["first_contact_s_middle"] > run.time[run.phases["pinch_hold"][1] - 1]


def test_integrator_mismatch_on_the_finger_stopped_early_is_twice_the_sshc(pinch_full: Runs) -> None:
    sshc, integ = pinch_full["sshc"][1], pinch_full["integrator"][1]
    assert integ["full_hold_mismatch_stopped_early"] >= 2.0 * sshc["full_hold_mismatch_stopped_early"]
    assert integ["full_hold_mismatch_all"] > sshc["full_hold_mismatch_all"]


def test_cylinder_is_held_through_the_pull_under_the_sshc(hand: HandSetup) -> None:
    run, met, sc = run_one(hand, "pull", "sshc", SimConfig())
    assert met["held"] == 1.0
    assert met["pull_max_displacement_m"] < 0.01
    assert met["pull_contact_fingers"] >= 2
    # Without fingers the same force would have moved it far: the pull really pulls.
    a, b = sc.phases["pull"]
    assert sc.force is not None and np.linalg.norm(sc.force[3]) == pytest.approx(2.0)
    assert np.isfinite(run.object_pos[a:b]).all()


@pytest.mark.parametrize(
    ("scenario", "key"), [("push_along", "retained_fraction"), ("push_off", "residual_fraction")]
)
def test_torque_pushes_along_are_kept_and_off_are_rejected(hand: HandSetup, scenario: str, key: str) -> None:
    config = SimConfig(after_push_s=1.2)
    met = run_one(hand, scenario, "sshc", config)[1]
    assert abs(met["pushed_displacement_rad"]) > 0.05
    if scenario == "push_along":
        assert met[key] >= 0.6
    else:
        assert abs(met[key]) <= 0.1


def test_release_latency_is_measured(hand: HandSetup) -> None:
    config = SimConfig(pinch_s=2.0, squeeze_s=0.6, hold_s=0.8)
    sshc = run_one(hand, "release", "sshc", config)[1]
    integ = run_one(hand, "release", "integrator", config)[1]
    assert sshc["hold_contact_index"] > 0.9
    assert 0.0 < sshc["release_latency_s"] <= 0.6
    assert np.isnan(integ["release_latency_s"]) or integ["release_latency_s"] >= sshc["release_latency_s"]


def test_run_all_has_the_project_json_shape_and_is_seeded(hand: HandSetup) -> None:
    config = SimConfig(time_scale=0.2)
    a, _ = run_all(hand, config, scenarios=("push_off",), controllers=CONTROLLERS)
    b, _ = run_all(hand, config, scenarios=("push_off",), controllers=CONTROLLERS)
    assert set(a) == {"config", "scenarios"}
    assert set(a["scenarios"]["push_off"]) == set(CONTROLLERS)
    assert a["config"]["hand"] == "mpl"
    assert a == b
    assert all(isinstance(v, float) for v in a["scenarios"]["push_off"]["sshc"].values())
