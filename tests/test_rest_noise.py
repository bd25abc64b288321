"""The rest model's measured noise (sshc.features.rest_noise): used only where R_f is far off."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from sshc.config import ControllerConfig, read_controller_config, write_controller_config
from sshc.controllers.sshc import BatchedSSHC, SSHController
from sshc.estimation.defaults import default_params
from sshc.features.rest import RestHold
from sshc.features.rest_noise import SCALE_FLOOR, noise_scale, noise_start, noise_step, rescaled
from sshc.features.rest_state import as_rest_state
from sshc.features.sets import rest_features
from sshc.plants.kinematic import paper_hand
from sshc.scenarios import paper
from sshc.scenarios.trials import run_paired_push_trials
from sshc.synergy.linear import paper_synergy

PAPER_SD = float(np.sqrt(0.3))


def _controller(rest: RestHold) -> SSHController:
    # The filter assumes the paper's noise, whatever the plant's.
    return SSHController(default_params(paper_synergy(), feedback_variance=0.3), features=rest_features(rest))


@pytest.mark.parametrize(
    ("settings", "match"),
    [
        ({"noise_ratio": 1.0}, "noise_ratio: must be > 1"),
        ({"noise_ratio": math.nan}, "noise_ratio: must be > 1"),
        ({"noise_ratio": True}, "noise_ratio: expected a real number"),
        ({"noise_ratio": "2"}, "noise_ratio: expected a real number"),
        ({"noise_samples": 0}, "noise_samples: must be an integer >= 1"),
        ({"noise_samples": 2.5}, "noise_samples: must be an integer >= 1"),
        ({"noise_samples": True}, "noise_samples: must be an integer >= 1"),
        ({"noise_window": 49}, "noise_window: must be an integer >= 50"),
    ],
)
def test_the_settings_are_checked_by_name(settings: dict[str, object], match: str) -> None:
    with pytest.raises(ValueError, match=match):
        RestHold(**settings)  # type: ignore[arg-type]


def test_the_measured_ratio_is_the_mean_squared_second_difference_over_six_r() -> None:
    # Against the direct formula on a whole stream: two members, per-joint R_f, one member's
    # readings skipped at some steps (a skipped reading is left out, the next difference spans it).
    rng = np.random.default_rng(5)
    r_diag = np.array([[0.2, 0.3, 0.5], [0.1, 0.1, 0.4]])
    r_f = np.stack([np.diag(r) for r in r_diag])
    y = 0.3 + rng.normal(0.0, 0.2, (400, 2, 3))
    testing = np.ones((400, 2), dtype=bool)
    testing[rng.random(400) < 0.2, 1] = False
    noise = noise_start(2, 3, r_f)
    for k in range(400):
        noise = noise_step(noise, y[k], testing[k])
    for b in range(2):
        kept = y[testing[:, b], b]
        second = kept[2:] - 2.0 * kept[1:-1] + kept[:-2]
        expected = np.mean(second**2 / (6.0 * r_diag[b]))
        assert noise.differences[b] == len(kept) - 2
        assert noise.total[b] / noise.differences[b] == pytest.approx(expected, rel=1e-12)
    scale, used = noise_scale(noise, 2.0, 50)
    # sd 0.2 against R_f sd 0.32-0.71: member 0's ratio is under 1/2 on average (0.39), member 1's not.
    assert np.allclose(scale**2, noise.total / noise.differences)
    assert used.tolist() == [bool(scale[0] < 0.5), bool(scale[1] < 0.5)]


def test_the_measured_noise_waits_for_its_samples_and_is_floored() -> None:
    noise = noise_start(1, 3, np.eye(3)[None] * 0.3)
    for k in range(51):  # 51 readings: 49 second differences, all zero
        noise = noise_step(noise, np.full((1, 3), 0.2), np.ones(1, dtype=bool))
        scale, used = noise_scale(noise, 2.0, 50)
        assert not used[0], k
    noise = noise_step(noise, np.full((1, 3), 0.2), np.ones(1, dtype=bool))
    scale, used = noise_scale(noise, 2.0, 50)
    assert used[0] and scale[0] == SCALE_FLOOR
    innovation, sizes = rescaled(np.array([[0.3, 0.0]]), np.array([[0.2, 0.5, 0.6]]), scale, used, 3, 0.55)
    assert np.array_equal(innovation, np.array([[0.3 / SCALE_FLOOR, 0.0]]))
    assert np.array_equal(sizes, np.array([[0.55, 0.55, 0.55]]))  # capped at the rest model's size


@pytest.mark.parametrize("plant_sd", [0.0, 0.05])
def test_quieter_feedback_than_r_f_is_tested_as_it_is(plant_sd: float) -> None:
    # With the paper's R_f and feedback far quieter, the 0.3 push reads as 7.5 nats in 1 s against
    # a threshold of 11.75: weighed with R_f it is never found. With the noise measured, its 0.3
    # stands out by 6 sd per sample (at 0.05) and it is found within a few samples and kept whole.
    along, direction = paper.along(), paper.push_direction_along()
    plant = paper_hand(noise_sd=plant_sd)
    seeds = [[1], [2], [3]]
    kept = run_paired_push_trials(_controller(RestHold()), plant, along, direction, seeds)
    deaf = run_paired_push_trials(_controller(RestHold(noise_ratio=math.inf)), plant, along, direction, seeds)
    for row in kept:
        assert row["fraction"] == pytest.approx(1.0, abs=0.06)
    for row in deaf:
        assert abs(row["fraction"]) < 0.05


def _session(sd: float, seed: int, steps: int) -> tuple[np.ndarray, np.ndarray]:
    """Feedback (T, 3) of noise ``sd`` with pushes of each joint, commands (T, 2) in bursts."""
    rng = np.random.default_rng(seed)
    feedback = paper_synergy()(np.array([0.4, -0.3])) + rng.normal(0.0, sd, (steps, 3))
    for start in range(150, steps - 100, 230):
        feedback[start : start + 60, int(rng.integers(3))] += rng.choice([-1.0, 1.0]) * 0.4
    feedback[rng.random((steps, 3)) < 0.02] = np.nan
    command = np.zeros((steps, 2))
    command[(np.arange(steps) % 700) < 25] = 0.3
    return feedback, command


def test_at_the_noise_r_f_assumes_the_measurement_changes_nothing() -> None:
    # The paper's noise, its R_f: the measured sd stays within a factor 2 of it, so every output
    # is that of the rest model weighing the feedback with R_f alone, bit for bit.
    feedback, command = _session(PAPER_SD, 8, 3000)
    a, b = _controller(RestHold()), _controller(RestHold(noise_ratio=math.inf))
    for k in range(3000):
        assert np.array_equal(a.step(feedback[k], command[k]), b.step(feedback[k], command[k])), k
    assert a.summary() == b.summary()
    assert a.summary()["push_restarts"] >= 1


def test_one_member_uses_the_measured_noise_as_the_batch_form_bit_for_bit() -> None:
    # Quiet feedback (sd 0.05 against the paper's R_f): the measured noise is used in every rest.
    feedback, command = _session(0.05, 9, 2500)
    one, batch = _controller(RestHold()), _controller(RestHold())
    k_rest = batch.feature_names.index("rest_hold")
    states = batch.batch._feature_states
    states[k_rest] = as_rest_state(states[k_rest])
    for k in range(2500):
        assert np.array_equal(one.step(feedback[k], command[k]), batch.step(feedback[k], command[k])), k
        assert np.array_equal(one.state.x, batch.state.x), k
    a, b = one.feature_state("rest_hold"), batch.feature_state("rest_hold")
    for name, x, y in zip(a.noise._fields, a.noise, b.noise, strict=True):
        assert np.array_equal(x, y), name
    assert one.summary() == batch.summary()
    assert one.summary()["push_restarts"] >= 5  # the pushes of 0.4 were found


@pytest.mark.parametrize("members", [1, 2])
def test_the_noise_is_measured_over_the_first_window_of_a_rest(members: int) -> None:
    # 700 samples of rest after 10 of settling: the first 500 second differences are measured,
    # then the measurement stops (one member's form and the batch form alike).
    g = paper_synergy()
    params = default_params(g, feedback_variance=0.3)
    ctl = BatchedSSHC(params, members, features=rest_features())
    rng = np.random.default_rng(3)
    for _ in range(720):
        ctl.step(g(np.zeros(2)) + rng.normal(0.0, 0.05, (members, 3)), np.zeros((members, 2)))
    noise = ctl.feature_state("rest_hold").noise
    assert noise.differences.tolist() == [500.0] * members
    # sd 0.05 against R_f sd 0.548: the measured ratio of variances, from 500 differences.
    assert np.allclose(noise.total / noise.differences, 0.05**2 / 0.3, rtol=0.2)


def test_the_configuration_file_round_trips_the_noise_settings(tmp_path: Path) -> None:
    for rest in (RestHold(noise_ratio=math.inf), RestHold(noise_ratio=3.0, noise_samples=80)):
        path = tmp_path / "c.toml"
        write_controller_config(ControllerConfig(rest_hold=rest, push_restart=None), path)
        assert read_controller_config(path).rest_hold == rest
