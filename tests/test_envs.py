"""The Gymnasium wrappers of the plants, checked with Gymnasium's own environment checker."""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import pytest

gymnasium = pytest.importorskip("gymnasium")
from gymnasium.utils.env_checker import check_env  # noqa: E402

from sshc import IntegratorController, SSHController, default_params, paper_hand, paper_synergy  # noqa: E402
from sshc.envs import ControlSpaceEnv, HandEnv, plant_joint_limits  # noqa: E402
from sshc.plants.hands import synergy_hand  # noqa: E402
from sshc.synergy.base import Box  # noqa: E402
from synthetic_maps import TanhSynergy  # noqa: E402

DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data"


def checked(env: gymnasium.Env) -> None:
    """Gymnasium's checker, with its warnings turned into failures (but one advice: the joint boxes
    are the plant's units on purpose; ``gymnasium.wrappers.RescaleAction`` maps them to [-1, 1])."""
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        warnings.filterwarnings("ignore", message=".*we recommend using a symmetric and normalized space")
        check_env(env, skip_render_check=True)


def test_paper_hand_env_passes_check_env_and_has_the_joint_limit_boxes() -> None:
    env = HandEnv(paper_hand())
    checked(env)
    np.testing.assert_array_equal(env.action_space.low, [-1.0, -1.0, -1.0])
    np.testing.assert_array_equal(env.action_space.high, [1.0, 1.0, 1.0])
    margin = 6 * np.sqrt(0.3)
    np.testing.assert_allclose(env.observation_space.high, 1.0 + margin)


def test_20_joint_hand_env_passes_check_env() -> None:
    g = TanhSynergy(20, 2, seed=5)
    plant = synergy_hand(g, Box.uniform(20, -3.0, 3.0), noise_sd=0.05)
    checked(HandEnv(plant, target=np.zeros(20), horizon=20))


def test_mpl_hand_env_from_the_roc_tables() -> None:
    if not DATA.is_dir():
        pytest.skip("shared data folder missing")
    from sshc.plants.hands import mpl_hand
    from sshc.synergy.roc import CombinedRocSynergy, read_roc_tables

    tables = read_roc_tables(DATA / "mpl_gen3_roc.xml")
    env = HandEnv(mpl_hand(CombinedRocSynergy([tables["Power Grasp"], tables["Tip Grasp"]])))
    checked(env)
    assert env.action_space.shape == (20,)


def test_equal_seeds_give_equal_episodes_and_the_horizon_truncates() -> None:
    env = HandEnv(paper_hand(), horizon=5)
    runs = []
    for _ in range(2):
        obs, _ = env.reset(seed=7)
        rows = [obs]
        truncated = False
        for k in range(5):
            obs, reward, terminated, truncated, info = env.step(np.zeros(3))
            rows.append(obs)
            assert not terminated and reward == 0.0 and info["step"] == k + 1
        assert truncated
        runs.append(np.stack(rows))
    np.testing.assert_array_equal(runs[0], runs[1])
    other, _ = env.reset(seed=8)
    assert not np.array_equal(other, runs[0][0])


def test_reward_is_minus_the_mean_squared_distance_to_the_target() -> None:
    env = HandEnv(paper_hand(noise_sd=0.0, slot_object=False), target=[0.0, 0.0, 0.0])
    obs, _ = env.reset(seed=0)
    np.testing.assert_array_equal(obs, [1.0, 1.0, -1.0])
    for _ in range(10):  # the box-car servo settles within 7 samples
        _, reward, *_ = env.step(np.zeros(3))
    assert reward == 0.0
    env.reset(seed=0, options={"target": [1.0, 1.0, 1.0]})
    _, reward, *_ = env.step(np.array([1.0, 1.0, -1.0]))
    assert reward == pytest.approx(-4.0 / 3.0)


def test_reset_options_start_at_a_posture_and_bad_input_is_refused() -> None:
    env = HandEnv(paper_hand(noise_sd=0.0))
    _, info = env.reset(options={"posture": [0.5, 0.5, -0.5]})
    np.testing.assert_array_equal(info["actual"], [0.5, 0.5, -0.5])
    with pytest.raises(ValueError, match="options: unknown keys"):
        env.reset(options={"postur": [0.0, 0.0, 0.0]})
    with pytest.raises(ValueError, match="action"):
        env.step(np.zeros(4))
    with pytest.raises(ValueError, match="horizon"):
        HandEnv(paper_hand(), horizon=0)
    with pytest.raises(ValueError, match="joint_limits"):
        HandEnv(paper_hand(), joint_limits=Box.uniform(2, -1.0, 1.0))


@pytest.mark.parametrize("kind", ["sshc", "integrator"])
def test_control_space_env_passes_check_env_and_moves_along_the_map(kind: str) -> None:
    g = paper_synergy()
    controller = (
        SSHController(default_params(g, feedback_variance=0.3)) if kind == "sshc" else IntegratorController(g)
    )
    env = ControlSpaceEnv(paper_hand(slot_object=False), controller, max_speed=1.0, horizon=50)
    checked(env)
    assert env.action_space.shape == (2,) and env.observation_space.shape == (5,)
    obs, _ = env.reset(seed=1)
    start = obs[3:].copy()
    for _ in range(25):
        obs, *_ = env.step(np.array([1.0, 0.0]))
    assert obs[3] > start[0] + 0.2  # p1 grew under a positive p1 command
    assert env.observation_space.contains(obs)


def test_mujoco_hand_env_passes_check_env() -> None:
    pytest.importorskip("mujoco")
    from sshc.sim.plant import MujocoHand

    plant = MujocoHand(noise_sd=0.01)
    limits = plant_joint_limits(plant)
    assert limits.dim == 20 and np.all(limits.upper > limits.lower)
    checked(HandEnv(plant, horizon=10))


def test_rescale_action_gives_the_normalised_box_gymnasium_recommends() -> None:
    from gymnasium.wrappers import RescaleAction

    plant = synergy_hand(TanhSynergy(20, 2, seed=5), Box.uniform(20, -3.0, 1.0), noise_sd=0.05)
    env = RescaleAction(HandEnv(plant, horizon=10), -1.0, 1.0)
    np.testing.assert_array_equal(env.action_space.low, -np.ones(20))
    env.reset(seed=0)
    *_, info = env.step(np.ones(20))
    for _ in range(8):
        *_, info = env.step(np.ones(20))
    assert np.all(info["actual"] <= 1.0) and np.max(info["actual"]) == pytest.approx(1.0)
