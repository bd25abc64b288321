"""The Bayesian contact observer: exact posterior of the contact, held at a quantile, restarted at
the median when the command reverses."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from sshc.plants.kinematic import paper_hand
from sshc.scenarios import paper
from sshc.scenarios.bayes_observer import BayesContactObserver
from sshc.scenarios.reproduce import ReproduceConfig, make_controllers
from sshc.scenarios.simulate import simulate
from sshc.synergy.linear import paper_synergy

GRID = np.linspace(0.0, 1.0, 1001)
TRUE_CONTACT = 0.9  # p1 at which the slot object stops index and thumb


def _observer(noise_sd: float, **kwargs: Any) -> BayesContactObserver:
    return BayesContactObserver(
        paper_synergy(),
        np.zeros(2),
        np.array([1.0, 0.0]),
        stopped_joints=(1, 2),
        closing_direction=paper_hand().closing_direction,
        noise_sd=noise_sd,
        grid=GRID,
        **kwargs,
    )


def test_nearly_noise_free_it_finds_the_contact_and_releases_like_the_oracle() -> None:
    observer = _observer(0.01)
    hold = 1.0
    traj = simulate(observer, paper_hand(noise_sd=0.01), paper.release(hold), np.random.default_rng(0))
    # Before the reversal the posterior sits on the contact and the hand presses on the object.
    reversal = int(np.searchsorted(traj.time, 0.2 + 0.9 / 0.5 + hold - 1e-9))
    assert traj.actual[reversal - 1, 1] == pytest.approx(paper.OBJECT_LIMITS[1])
    assert paper.release_latency(traj, hold) == pytest.approx(0.14, abs=0.021)  # the oracle's, +- 1 sample


def test_posterior_concentrates_on_the_true_contact_under_the_paper_noise() -> None:
    observer = _observer(float(np.sqrt(0.3)))
    simulate(observer, paper_hand(), paper.release(4.0), np.random.default_rng(1))
    posterior = observer.posterior()
    assert posterior.sum() == pytest.approx(1.0)
    mean = float(GRID @ posterior)
    sd = float(np.sqrt(((GRID - mean) ** 2) @ posterior))
    # 200 plateau samples of index and thumb at sd 0.548: the Cramer-Rao sd is 0.027; the
    # opening after the reversal adds more. The true contact lies within 4 sd of the mean.
    assert sd < 0.05
    assert abs(mean - TRUE_CONTACT) < 4 * sd


def test_it_releases_sooner_than_the_filter_alone_while_holding_the_object() -> None:
    config = ReproduceConfig(trials=1, stall_restart=False)
    sshc = make_controllers(config)["sshc"]
    observer = _observer(config.noise_sd)
    plant = paper_hand(noise_sd=config.noise_sd)
    hold, off, faster = 1.0, 0, 0
    seeds = range(20)
    for seed in seeds:
        ours = simulate(observer, plant, paper.release(hold), np.random.default_rng(seed))
        theirs = simulate(sshc, plant, paper.release(hold), np.random.default_rng(seed))
        off += paper.released_before_reversal(ours, hold) == 1.0
        faster += paper.release_latency(ours, hold) < paper.release_latency(theirs, hold)
    # Held at the 0.95 quantile the hand leaves the object early with probability about 0.05:
    # 6 or more of 20 would have binomial probability below 3e-4.
    assert off <= 5
    assert faster >= 15


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"grid": np.array([0.0, 0.5, 0.4])}, "grid"),
        ({"grid": np.array([0.5])}, "grid"),
        ({"hold_quantile": 1.0}, "hold_quantile"),
        ({"restart_quantile": 0.0}, "restart_quantile"),
        ({"stopped_joints": ()}, "stopped_joints"),
        ({"stopped_joints": (3,)}, "stopped_joints"),
        ({"noise_sd": 0.0}, "noise_sd"),
        ({"path_velocity": np.zeros(2)}, "path_velocity"),
    ],
)
def test_bad_settings_are_refused_by_name(kwargs: dict[str, Any], match: str) -> None:
    settings: dict[str, Any] = {
        "synergy": paper_synergy(),
        "path_origin": np.zeros(2),
        "path_velocity": np.array([1.0, 0.0]),
        "stopped_joints": (1, 2),
        "closing_direction": paper_hand().closing_direction,
        "noise_sd": 0.5,
        "grid": GRID,
    }
    with pytest.raises(ValueError, match=match):
        BayesContactObserver(**(settings | kwargs))
