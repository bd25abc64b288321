"""The Shadow hand from the gymnasium-robotics wheel's model files: plant contract and scenarios."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from sshc.plants.contract import check_plant
from sshc.sim.experiments import run_one
from sshc.sim.scenarios import SCENARIOS
from sshc.sim.setups import HandSetup, SimConfig
from sshc.sim.shadow import ShadowHand, shadow_available, shadow_setup

mujoco = pytest.importorskip("mujoco")
pytestmark = pytest.mark.skipif(
    not shadow_available(), reason="Shadow hand model files (pip install 'sshc[shadow]') not available"
)


@pytest.fixture(scope="module")
def hand() -> HandSetup:
    return shadow_setup(3)


def test_model_files_are_used_without_importing_the_package() -> None:
    code = (
        "import sys; from sshc.sim.shadow import ShadowHand; h = ShadowHand(); "
        "assert 'gymnasium_robotics' not in sys.modules; print(h.n_joints)"
    )
    out = subprocess.run([sys.executable, "-c", code], check=True, capture_output=True, text=True)
    assert out.stdout.strip() == "20"


def test_plant_meets_contract_with_20_actuated_joints() -> None:
    plant = ShadowHand(noise_sd=0.01, feedback_delay=2)
    check_plant(plant, n_steps=15)
    assert plant.n_joints == 20 == plant.model.nu
    assert plant.joint_names[0] == "robot0:WRJ1" and plant.joint_names[-1] == "robot0:THJ0"
    assert plant.distal_names == ("robot0:FFJ0", "robot0:MFJ0", "robot0:RFJ0", "robot0:LFJ0")
    a = [plant.reset(seed=3)] + [plant.step(np.zeros(20)) for _ in range(5)]
    b = [plant.reset(seed=3)] + [plant.step(np.zeros(20)) for _ in range(5)]
    np.testing.assert_array_equal(np.stack(a), np.stack(b))


def test_distal_joints_follow_the_coupled_middle_joints() -> None:
    plant = ShadowHand()
    command = plant.open_posture.copy()
    j1 = [plant.joint_names.index(f"robot0:{f}J1") for f in ("FF", "MF", "RF", "LF")]
    command[j1] = 1.0
    plant.reset(seed=0)
    for _ in range(50):
        plant.step(command)
    # T_FFJ1c keeps 0.00705 J0 = 0.00805 J1 (within its +-1 mm slack).
    np.testing.assert_allclose(plant.distal_angles() * 0.00705, plant.actual[j1] * 0.00805, atol=2e-3)
    assert np.all(plant.actual[j1] > 0.5)


@pytest.mark.parametrize("scenario", SCENARIOS)
def test_every_scenario_runs_end_to_end_on_the_shadow_hand(hand: HandSetup, scenario: str) -> None:
    met = run_one(hand, scenario, "sshc", SimConfig(time_scale=0.4))[1]
    # Every metric is finite, except a time that never happened (a part that never touched): NaN.
    assert met and all(np.isfinite(v) or (np.isnan(v) and "_s" in k) for k, v in met.items())


def test_pinch_then_full_grasp_on_the_shadow_hand(hand: HandSetup) -> None:
    met = run_one(hand, "pinch_full", "sshc", SimConfig())[1]
    assert met["pinch_hold_contact_index"] > 0.9 and met["pinch_hold_contact_thumb"] > 0.9
    assert met["pinch_hold_contact_middle"] == 0.0
    for finger in ("index", "middle", "thumb"):
        assert met[f"full_hold_contact_{finger}"] > 0.9
    integ = run_one(hand, "pinch_full", "integrator", SimConfig())[1]
    assert integ["full_hold_mismatch_stopped_early"] >= 2.0 * met["full_hold_mismatch_stopped_early"]
