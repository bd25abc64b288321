"""The 20-joint plants, the joint-limited map and the boxed inverse-feedback baseline."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from sshc.controllers.inverse_feedback import InverseFeedbackController
from sshc.plants.contract import check_plant
from sshc.plants.hands import DEFAULT_NOISE_SD, closing_directions, human20_hand, mpl_hand
from sshc.synergy.eigengrasp import read_eigengrasps
from sshc.synergy.limited import JointLimitedSynergy
from sshc.synergy.mpl import MPL_HAND_LIMITS_RAD
from sshc.synergy.roc import CombinedRocSynergy, read_roc_tables

DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data"


@pytest.fixture(scope="module")
def roc_tables() -> dict:
    if not DATA.is_dir():
        pytest.skip("shared data folder missing")
    return read_roc_tables(DATA / "mpl_gen3_roc.xml")


@pytest.fixture(scope="module")
def power_tip(roc_tables: dict) -> CombinedRocSynergy:
    return CombinedRocSynergy([roc_tables["Power Grasp"], roc_tables["Tip Grasp"]])


@pytest.fixture(scope="module")
def eigen2():  # type: ignore[no-untyped-def]
    if not DATA.is_dir():
        pytest.skip("shared data folder missing")
    from sshc.synergy.eigengrasp import eigengrasp_synergy

    return eigengrasp_synergy(read_eigengrasps(DATA / "graspit_human_eigen_cgdb.xml"), 2)


def test_mpl_hand_passes_the_contract_with_the_paper_loop(power_tip: CombinedRocSynergy) -> None:
    plant = mpl_hand(power_tip)
    check_plant(plant)
    assert plant.n_joints == 20 and plant.boxcar == 7 and plant.feedback_delay == 1
    assert plant.noise_sd == DEFAULT_NOISE_SD == 0.05
    np.testing.assert_allclose(plant.joint_range.lower, [lo for lo, _ in MPL_HAND_LIMITS_RAD])
    check_plant(mpl_hand(power_tip, noise_sd=0.0, extra_delay=2, contact=np.full(20, 0.3)))


def test_human_hand_passes_the_contract(eigen2) -> None:  # type: ignore[no-untyped-def]
    box = eigen2.control_box
    plant = human20_hand(
        eigen2, open_position=box.clip(np.ones(2)), closed_position=box.clip(-2 * np.ones(2))
    )
    check_plant(plant)
    # Eigengrasp 1 of the CyberGlove set flexes the fingers for negative amplitudes.
    assert np.all(plant.closing_direction[[1, 5, 9, 13]] == 1.0)


def test_closing_direction_is_the_sign_of_the_path_and_plus_one_where_flat(
    power_tip: CombinedRocSynergy,
) -> None:
    signs = closing_directions(power_tip, [0.0, 0.0], [1.0, 0.0])
    delta = power_tip(np.array([1.0, 0.0])) - power_tip(np.zeros(2))
    moving = np.abs(delta) > 1e-12
    np.testing.assert_array_equal(signs[moving], np.sign(delta[moving]))
    path = np.linspace(0.0, 1.0, 101)[:, None] * np.array([1.0, 0.0])
    never = np.ptp(power_tip.evaluate_batch(path), axis=0) == 0.0
    assert never.any() and np.all(signs[never] == 1.0)  # joints the path never moves: flexion +1
    assert set(np.unique(signs)) <= {-1.0, 1.0}


def test_each_joint_stops_at_its_own_contact(power_tip: CombinedRocSynergy) -> None:
    contact = np.full(20, np.nan)
    contact[[1, 5]] = 0.4  # index and middle MCP
    plant = mpl_hand(power_tip, noise_sd=0.0, contact=contact)
    plant.reset(seed=0)
    target = power_tip.joint_limits.clip(power_tip(np.array([0.6, 0.0])))
    for _ in range(12):
        plant.step(target)
    assert plant.actual[1] == pytest.approx(0.4) and plant.actual[5] == pytest.approx(0.4)
    free = np.isnan(contact)
    np.testing.assert_allclose(plant.actual[free], target[free], atol=1e-12)


def test_factories_refuse_a_map_of_the_other_hand(power_tip: CombinedRocSynergy, eigen2) -> None:  # type: ignore[no-untyped-def]
    with pytest.raises(ValueError, match="human hand"):
        human20_hand(power_tip)
    with pytest.raises(ValueError, match="MPL hand"):
        mpl_hand(eigen2)


def test_joint_limited_map_clips_and_zeroes_rows_beyond_limits(power_tip: CombinedRocSynergy) -> None:
    g = JointLimitedSynergy(power_tip)
    p = np.array([0.9, 0.2])
    raw = power_tip(p)
    lim = power_tip.joint_limits
    np.testing.assert_array_equal(g(p), lim.clip(raw))
    beyond = (raw > lim.upper) | (raw < lim.lower)
    assert beyond.any()
    jac = g.jacobian(p)
    assert np.all(jac[beyond] == 0.0)
    np.testing.assert_array_equal(jac[~beyond], power_tip.jacobian(p)[~beyond])
    np.testing.assert_array_equal(g.evaluate_batch(p[None, :])[0], g(p))
    assert JointLimitedSynergy(g).base is power_tip


def test_boxed_inverse_feedback_stays_in_the_box_and_follows_commands(power_tip: CombinedRocSynergy) -> None:
    ctl = InverseFeedbackController(power_tip, cutoff_hz=1.0, clip_to_box=True)
    plant = mpl_hand(power_tip, noise_sd=0.05)
    feedback = plant.reset(seed=4)
    ctl.reset()
    for _ in range(100):
        feedback = plant.step(ctl.step(feedback, np.array([0.5, 0.0])))
        assert power_tip.control_box.contains(ctl.position)
    # The low-passed baseline lags the 1.0 the command integrates to, but it closes instead of
    # stalling at the box edge.
    assert ctl.position[0] > 0.1
