"""The plant contract and the paper's kinematic hand."""

from __future__ import annotations

import numpy as np
import pytest

from sshc.plants.contract import check_plant
from sshc.plants.kinematic import KinematicHand, paper_hand
from sshc.synergy.base import Box


@pytest.mark.parametrize(
    "plant",
    [paper_hand(), paper_hand(noise_sd=0.0, slot_object=False), paper_hand(extra_delay=2)],
    ids=["paper", "quiet-free", "extra-delay"],
)
def test_every_plant_passes_the_contract(plant: KinematicHand) -> None:
    check_plant(plant)


def test_different_seeds_give_different_noise() -> None:
    plant = paper_hand()
    a = plant.reset(seed=1)
    b = plant.reset(seed=2)
    assert not np.array_equal(a, b)


def test_servo_is_a_seven_sample_boxcar_with_three_sample_group_delay() -> None:
    plant = paper_hand(noise_sd=0.0, slot_object=False)
    plant.reset(seed=0, posture=np.zeros(3))
    step = np.array([0.7, 0.7, 0.7])
    actual = []
    for _ in range(10):
        plant.step(step)
        actual.append(plant.actual[0])
    # After the i-th sample of a step the box-car holds i new commands out of 7: a ramp whose
    # middle (sample 4) is 3 samples after the first, the paper's control delay d_c = 3.
    expected = np.minimum(np.arange(1, 11) / 7.0, 1.0) * 0.7
    np.testing.assert_allclose(actual, expected, atol=1e-12)


def test_feedback_is_one_sample_late_and_noise_free_when_asked() -> None:
    plant = paper_hand(noise_sd=0.0, slot_object=False)
    plant.reset(seed=0, posture=np.zeros(3))
    fb = plant.step(np.ones(3))
    np.testing.assert_array_equal(fb, plant.actual)  # read at the next sample: actual[k] at k + 1


def test_slot_object_stops_each_finger_at_its_limit_and_releases_on_opening() -> None:
    plant = paper_hand(noise_sd=0.0)
    plant.reset(seed=0)
    for _ in range(10):
        plant.step(np.zeros(3))  # command the fully closed hand
    np.testing.assert_allclose(plant.actual, [0.6, 0.1, -0.1])
    for _ in range(10):
        plant.step(np.array([1.0, 1.0, -1.0]))
    np.testing.assert_allclose(plant.actual, [1.0, 1.0, -1.0])


def test_hold_overrides_the_servo_until_release() -> None:
    plant = paper_hand(noise_sd=0.0, slot_object=False)
    plant.reset(seed=0, posture=np.array([0.5, 0.5, -0.5]))
    plant.hold((0,), [0.2])
    for _ in range(5):
        plant.step(np.array([0.5, 0.5, -0.5]))
    assert plant.actual[0] == 0.2
    plant.release()
    plant.step(np.array([0.5, 0.5, -0.5]))
    assert plant.actual[0] == 0.5


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"closing_direction": [1, 0, 1]}, "closing_direction"),
        ({"noise_sd": -1.0}, "noise_sd"),
        ({"feedback_delay": 0}, "feedback_delay"),
        ({"boxcar": 0}, "boxcar"),
        ({"joint_range": Box.uniform(2, -1, 1)}, "joint_range"),
    ],
)
def test_bad_plant_settings_are_named(kwargs: dict, message: str) -> None:
    base = {
        "open_posture": [1.0, 1.0, -1.0],
        "closing_direction": [-1, -1, 1],
        "joint_range": Box.uniform(3, -1, 1),
    }
    with pytest.raises(ValueError, match=message):
        KinematicHand(**(base | kwargs))
