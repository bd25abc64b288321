"""The MuJoCo MPL-like hand: model, plant contract, servo accuracy, contacts on the slot object."""

from __future__ import annotations

import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from sshc.plants.contract import check_plant
from sshc.sim.experiments import benchmark_real_time_factor
from sshc.sim.metrics import scenario_metrics
from sshc.sim.mpl_model import (
    DEFAULT_FORCE_LIMIT,
    DEFAULT_KP,
    FINGERS,
    HandParams,
    ObjectSpec,
    build_model,
    mpl_hand_xml,
    slot_object,
)
from sshc.sim.plant import PARTS, MujocoHand
from sshc.sim.runs import CONTROLLERS, GraspRun, run_scenario
from sshc.sim.scenarios import build_scenario
from sshc.sim.setups import HandSetup, SimConfig, mpl_setup
from sshc.sim.synergies import MPL_SEPARATION_GAIN
from sshc.synergy.mpl import MPL_HAND_JOINT_NAMES, MPL_HAND_LIMITS_RAD

# The modules above import MuJoCo only when a model is compiled; every test here compiles one.
mujoco = pytest.importorskip("mujoco")

DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data"
ROC = DATA / "mpl_gen3_roc.xml"
needs_data = pytest.mark.skipif(not ROC.is_file(), reason="shared data (mpl_gen3_roc.xml) not available")


def test_sim_package_imports_without_mujoco() -> None:
    code = (
        "import sys, sshc, sshc.sim, sshc.sim.mpl_model; "
        "sshc.sim.mpl_model.mpl_hand_xml(); assert 'mujoco' not in sys.modules"
    )
    subprocess.run([sys.executable, "-c", code], check=True)


def test_model_has_mpl_joints_actuators_and_sensors() -> None:
    m = build_model()
    assert m.njnt == m.nu == m.nsensor == 20
    assert [m.joint(i).name for i in range(m.njnt)] == list(MPL_HAND_JOINT_NAMES)
    assert np.all(m.jnt_type == mujoco.mjtJoint.mjJNT_HINGE)
    np.testing.assert_allclose(m.jnt_range, np.array(MPL_HAND_LIMITS_RAD), atol=1e-9)
    np.testing.assert_allclose(m.actuator_ctrlrange, np.array(MPL_HAND_LIMITS_RAD), atol=1e-9)
    assert list(m.actuator_trnid[:, 0]) == list(range(20))
    assert list(m.sensor_objid) == list(range(20))
    assert np.all(m.sensor_type == mujoco.mjtSensor.mjSENS_JOINTPOS)
    np.testing.assert_allclose(m.actuator_gainprm[:, 0], DEFAULT_KP)
    np.testing.assert_allclose(m.actuator_forcerange[:, 1], DEFAULT_FORCE_LIMIT)
    assert np.all(m.actuator_forcelimited)
    assert m.opt.timestep == pytest.approx(0.002)


def test_objects_are_generated_with_mass_and_joint() -> None:
    objects = [
        slot_object(),
        ObjectSpec("cylinder", (0.0, 0.06, 0.05), (0.02, 0.05), mass=0.2, euler_deg=(0, 90, 0), name="can"),
        ObjectSpec("block", (0.0, 0.06, 0.1), (0.01, 0.01, 0.01), mass=0.02, name="cube"),
        ObjectSpec("sphere", (0.0, 0.06, 0.15), (0.02,), mass=0.05, friction=0.8, name="ball"),
    ]
    m = build_model(objects=objects)
    assert m.body("slot").jntnum == 0  # mounted
    assert m.body("slot").geomnum == 2  # block plus step
    for name, mass in (("can", 0.2), ("cube", 0.02), ("ball", 0.05)):
        assert m.body(name).jntnum == 1
        assert m.body_mass[m.body(name).id] == pytest.approx(mass)
    assert m.geom("ball").friction[0] == pytest.approx(0.8)
    with pytest.raises(ValueError, match="unique"):
        mpl_hand_xml(objects=[objects[1], objects[1]])
    with pytest.raises(ValueError, match="size"):
        ObjectSpec("sphere", (0, 0, 0), (0.01, 0.02))


def test_plant_meets_contract_and_is_deterministic() -> None:
    plant = MujocoHand(noise_sd=0.02, feedback_delay=2)
    check_plant(plant, n_steps=25)
    a = [plant.reset(seed=5)] + [plant.step(np.full(20, 0.3)) for _ in range(10)]
    b = [plant.reset(seed=5)] + [plant.step(np.full(20, 0.3)) for _ in range(10)]
    c = [plant.reset(seed=6)] + [plant.step(np.full(20, 0.3)) for _ in range(10)]
    np.testing.assert_array_equal(np.stack(a), np.stack(b))
    assert not np.array_equal(np.stack(a), np.stack(c))
    with pytest.raises(ValueError, match="timesteps"):
        MujocoHand(dt=0.021)


def test_feedback_delay_shows_an_earlier_sample() -> None:
    plant = MujocoHand(noise_sd=0.0, feedback_delay=3)
    plant.reset(seed=0)
    actual = []
    feedback = []
    for _ in range(8):
        feedback.append(plant.step(np.full(20, 0.5)))
        actual.append(plant.actual)
    np.testing.assert_allclose(feedback[5], actual[3])


def test_posture_is_reached_in_free_space_within_the_gravity_sag() -> None:
    """Static error of a position servo with stiffness kp under a load torque tau is tau / kp.

    The only load in free space is gravity, so each joint should settle within
    ``|tau_gravity| / kp`` (taken at the target, doubled for the coupling of joints in a chain)
    plus 2 mrad for what remains of the 50 ms transient after 1 s.
    """
    lower, upper = np.array(MPL_HAND_LIMITS_RAD).T
    target = lower + 0.4 * (upper - lower)
    plant = MujocoHand(noise_sd=0.0)
    plant.reset(seed=0)
    for _ in range(50):
        plant.step(target)
    m, d = plant.model, mujoco.MjData(plant.model)
    d.qpos[:20] = target
    mujoco.mj_forward(m, d)
    tol = 2.0 * np.abs(d.qfrc_bias[:20]) / np.array(DEFAULT_KP) + 2e-3
    err = np.abs(plant.actual - target)
    assert np.all(err <= tol), f"errors {err.round(4)} over tolerance {tol.round(4)}"
    assert np.all(np.abs(plant.actuator_forces) <= np.array(DEFAULT_FORCE_LIMIT) + 1e-9)


def test_hold_pins_a_joint_and_torque_displaces_it() -> None:
    plant = MujocoHand(noise_sd=0.0)
    posture = np.clip(np.full(20, 0.4), *np.array(MPL_HAND_LIMITS_RAD).T)
    plant.reset(seed=0, posture=posture)
    plant.hold([1], [0.1])
    for _ in range(25):
        plant.step(posture)
    assert plant.actual[1] == pytest.approx(0.1, abs=0.03)
    plant.release()
    for _ in range(25):
        plant.step(posture)
    assert plant.actual[1] == pytest.approx(posture[1], abs=0.01)
    torque = np.zeros(20)
    torque[5] = 0.2  # middle MCP: 0.2 N m on a 2 N m/rad servo -> about 0.1 rad
    plant.apply_torque(torque, n_steps=40)
    for _ in range(40):
        plant.step(posture)
    shift = plant.actual[5] - posture[5]
    assert shift == pytest.approx(0.2 / DEFAULT_KP[5], rel=0.3)
    for _ in range(40):
        plant.step(posture)
    assert plant.actual[5] == pytest.approx(posture[5], abs=0.01)


def test_set_object_moves_a_free_object() -> None:
    ball = ObjectSpec("sphere", (0.0, 0.05, 0.03), (0.02,), mass=0.05, name="ball")
    plant = MujocoHand(objects=(ball,), params=HandParams())
    plant.reset(seed=0)
    before = plant.object_position()
    plant.set_object([0.01, 0.05, 0.04])
    np.testing.assert_allclose(plant.object_position() - before, [0.01, 0.0, 0.01], atol=1e-9)
    plant.reset(seed=0)
    np.testing.assert_allclose(plant.object_position() - before, [0.01, 0.0, 0.01], atol=1e-9)
    with pytest.raises(ValueError):
        plant.set_object(np.zeros(20))


#: Closing on the slot object from ``p = (0, 1 / gain)``: the middle finger flexed by the "Middle"
#: table at full weight, the path ``p = (x, 1)`` of the two tables superposed
#: (:class:`~sshc.synergy.roc.CombinedRocSynergy`), along which the slot object was sized.
SLOT_PATH_START = (0.0, 1.0 / MPL_SEPARATION_GAIN)
#: Close 2.4 s, hold 0.6 s (the release scenario's squeeze), then a short opening.
SLOT_CONFIG = SimConfig(pinch_s=2.4, squeeze_s=0.6, hold_s=0.2)

SlotRuns = dict[str, tuple[GraspRun, dict[str, float]]]


@pytest.fixture(scope="module")
def mpl_hand() -> HandSetup:
    return mpl_setup(ROC)


@pytest.fixture(scope="module")
def slot_runs(mpl_hand: HandSetup) -> SlotRuns:
    """The release scenario's grasp, started on the slot path, for the integrator and the SSHC."""
    scenario = build_scenario("release", mpl_hand, SLOT_CONFIG)
    scenario = replace(scenario, start_position=np.array(SLOT_PATH_START))
    out = {}
    for name in ("integrator", "sshc"):
        run = run_scenario(mpl_hand, scenario, name, SLOT_CONFIG)
        out[name] = (run, scenario_metrics(run, mpl_hand, scenario))
    return out


@needs_data
def test_slot_object_stops_fingers_at_different_angles(slot_runs: SlotRuns) -> None:
    """Integrator (open loop along the commanded path): middle meets the step first, index and
    thumb close further and touch later; all three in contact while holding."""
    run, met = slot_runs["integrator"]
    touching = run.touching()
    assert run.contact_force.shape == (run.time.size, len(PARTS))
    first = {p: run.time[np.argmax(touching[:, i])] for i, p in enumerate(PARTS) if touching[:, i].any()}
    assert first["middle"] < first["index"] < first["thumb"]
    for finger in ("index", "middle", "thumb"):
        assert met[f"hold_contact_{finger}"] > 0.9
    assert not touching[:, PARTS.index("palm")].any()
    # Index and middle MCP/PIP/DIP get the same commands near the end; the object stops them apart.
    flexion = run.actual[run.phases["hold"][1] - 1].reshape(5, 4)[:, 1:].sum(axis=1)
    assert flexion[FINGERS.index("index")] - flexion[FINGERS.index("middle")] > 0.1
    assert met["hold_grip_force"] > 0.5


@needs_data
def test_sshc_holds_the_slot_object_with_less_mismatch_than_the_integrator(slot_runs: SlotRuns) -> None:
    sshc, integ = slot_runs["sshc"][1], slot_runs["integrator"][1]
    for finger in ("index", "middle"):
        assert sshc[f"hold_contact_{finger}"] > 0.9
        assert sshc[f"hold_mismatch_{finger}"] < integ[f"hold_mismatch_{finger}"]
    assert sshc["hold_mismatch_all"] < 0.75 * integ["hold_mismatch_all"]


@needs_data
def test_benchmark_prints_a_factor(mpl_hand: HandSetup, capsys: pytest.CaptureFixture[str]) -> None:
    factors = benchmark_real_time_factor(mpl_hand, SimConfig(time_scale=0.1), repeats=1)
    assert set(factors) == {*CONTROLLERS, "plant"}
    assert all(f > 0 for f in factors.values())
    assert capsys.readouterr().out.count("x real time") == len(factors)


def test_presented_object_floats_until_let_go_then_falls_freely() -> None:
    """A presented ball keeps its pose on its springs; let go, it falls as 0.5 g t^2 (no contacts)."""
    ball = ObjectSpec("sphere", (0.0, 0.05, 0.15), (0.02,), mass=0.05, name="ball", presented=True)
    plant = MujocoHand(objects=(ball,))
    plant.reset(seed=0)
    start = plant.object_position()
    for _ in range(25):
        plant.step(plant.open_posture)
    np.testing.assert_allclose(plant.object_position(), start, atol=1e-6)
    plant.let_go()
    for _ in range(6):
        plant.step(plant.open_posture)
    drop = start[2] - plant.object_position()[2]
    assert drop == pytest.approx(0.5 * 9.81 * 0.12**2, rel=0.05)
    state = plant.object_state()
    assert state["velocity"][2] == pytest.approx(-9.81 * 0.12, rel=0.05)
    plant.reset(seed=0)  # springs and weightlessness come back
    for _ in range(10):
        plant.step(plant.open_posture)
    np.testing.assert_allclose(plant.object_position(), start, atol=1e-6)


def test_force_on_a_finger_and_on_a_free_object() -> None:
    """A push on the middle distal phalanx flexes the middle finger while it lasts; a force on a
    free block in free fall adds F / m to its acceleration."""
    plant = MujocoHand()
    posture = np.clip(np.full(20, 0.3), *np.array(MPL_HAND_LIMITS_RAD).T)
    plant.reset(seed=0, posture=posture)
    assert plant.finger_bodies("middle")[-1] == "middle_distal"
    for _ in range(30):
        plant.step(posture)
    settled = plant.actual[5:8].sum()
    plant.apply_force("middle_distal", [0.0, 0.0, 1.0], n_steps=30)  # +z: toward the palmar side
    for _ in range(30):
        plant.step(posture)
    pushed = plant.actual[5:8].sum() - settled
    for _ in range(40):
        plant.step(posture)
    assert pushed > 0.05
    assert abs(plant.actual[5:8].sum() - settled) < 0.1 * pushed
    cube = ObjectSpec("block", (0.0, 0.05, 0.2), (0.01, 0.01, 0.01), mass=0.1, name="cube")
    plant = MujocoHand(objects=(cube,))
    plant.reset(seed=0)
    z0 = plant.object_position()[2]
    plant.apply_force("cube", [0.0, 0.0, 2.0], n_steps=10)
    for _ in range(10):
        plant.step(plant.open_posture)
    rise = plant.object_position()[2] - z0
    assert rise == pytest.approx(0.5 * (2.0 / 0.1 - 9.81) * 0.2**2, rel=0.05)
