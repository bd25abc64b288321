"""The scenarios a sweep cell runs, per hand: one batched job over a cell's seeds, per-trial metrics.

Each scenario is the study's own (:mod:`sshc.scenarios.paper` for the paper's hand,
:mod:`sshc.scenarios.hands` for the MPL hand in the built-in ``Power Grasp, Tip Grasp`` space, so
that a worker needs no data files) and its metrics are the study's, one value per trial. Trial
``k`` draws its plant noise from the entropy ``[0, scenario id, variant, k]``: the stream of trial
``k`` of ``sshc reproduce`` (``sshc evaluate`` for the MPL hand) with ``--seed 0``.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import replace
from functools import cache, partial
from typing import Any

import numpy as np

from sshc.config import ControllerConfig
from sshc.controllers.sshc import SSHController
from sshc.scenarios import hands, paper
from sshc.scenarios.pushes import manifold_normal
from sshc.scenarios.trials import run_paired_push_trials, run_trials

__all__ = [
    "DEFAULT_NOISE_SD",
    "HANDS",
    "HIGHER_IS_BETTER",
    "SCENARIOS",
    "default_config",
    "run_scenario",
]

#: The hands a sweep knows.
HANDS = ("paper", "mpl")
#: The plant's feedback noise sd per hand when a spec does not say (the studies' defaults).
DEFAULT_NOISE_SD = {"paper": float(np.sqrt(0.3)), "mpl": 0.05}
#: Metrics for which a larger value is better (every other metric: smaller is better).
HIGHER_IS_BETTER = frozenset({"retained_fraction", "free_closure"})
#: Hold times of the release scenario, s (the studies' four).
RELEASE_HOLD_TIMES = paper.RELEASE_HOLD_TIMES

#: Per-trial metric columns of a scenario: ``{metric: [value per seed]}``.
Columns = dict[str, list[float]]


@cache
def _mpl_task() -> hands.HandTask:
    from sshc.scenarios.tasks import mpl_task
    from sshc.synergy.builtin import builtin_roc_tables

    return mpl_task(builtin_roc_tables(), ("Power Grasp", "Tip Grasp"))


def default_config(hand: str) -> ControllerConfig:
    """The controller a hand's study runs without ``--config``: on the paper's hand the project's
    default :class:`~sshc.config.ControllerConfig`, on the MPL hand the same with the 20-joint
    evaluation's ``q_p_scale``."""
    config = ControllerConfig()
    if hand == "mpl":
        from sshc.scenarios.evaluate import HAND_Q_P_SCALE

        return replace(config, filter=replace(config.filter, q_p_scale=HAND_Q_P_SCALE))
    return config


def _controller(hand: str, config: ControllerConfig, noise_sd: float) -> SSHController:
    if hand == "mpl":
        from sshc.synergy.limited import JointLimitedSynergy

        g: Any = JointLimitedSynergy(_mpl_task().synergy)
    else:
        from sshc.synergy.linear import paper_synergy

        g = paper_synergy()
    return SSHController(config.params(g, feedback_variance=noise_sd**2), features=config.features())


def _seeds(scenario_id: int, seeds: Sequence[int], variant: int = 0) -> list[list[int]]:
    return [[0, scenario_id, variant, int(s)] for s in seeds]


def _columns(rows: list[dict[str, float]], names: dict[str, str] | None = None) -> Columns:
    keys = list(rows[0]) if names is None else list(names)
    return {(k if names is None else names[k]): [float(r[k]) for r in rows] for k in keys}


def _worst(columns: Columns, keys: list[str]) -> list[float]:
    """Per trial, the largest of ``keys``; NaN if any is NaN (a trial that never released)."""
    stacked = np.array([columns[k] for k in keys])
    with np.errstate(invalid="ignore"):
        worst = np.where(np.isnan(stacked).any(axis=0), np.nan, stacked.max(axis=0))
    return [float(v) for v in worst]


# --- the paper's hand (scenario ids as in sshc.scenarios.reproduce) ---------------------------


def _paper_fig5(ctl: SSHController, noise_sd: float, seeds: Sequence[int]) -> Columns:
    from sshc.plants.kinematic import paper_hand

    rows = run_trials(ctl, paper_hand(noise_sd=noise_sd), paper.fig5(), paper.fig5_metrics, _seeds(1, seeds))
    return _columns(rows)


def _paper_release(ctl: SSHController, noise_sd: float, seeds: Sequence[int]) -> Columns:
    from sshc.plants.kinematic import paper_hand

    plant = paper_hand(noise_sd=noise_sd)
    out: Columns = {}
    for i, hold in enumerate(RELEASE_HOLD_TIMES):
        metric = partial(lambda traj, h: {"v": paper.release_latency(traj, h)}, h=hold)
        rows = run_trials(ctl, plant, paper.release(hold), metric, _seeds(2, seeds, i))
        out[f"latency_s_T{hold:g}"] = [r["v"] for r in rows]
    out["latency_s"] = _worst(out, list(out))
    return out


def _paper_along(ctl: SSHController, noise_sd: float, seeds: Sequence[int]) -> Columns:
    from sshc.plants.kinematic import paper_hand

    plant = paper_hand(noise_sd=noise_sd)
    rows = run_paired_push_trials(ctl, plant, paper.along(), paper.push_direction_along(), _seeds(3, seeds))
    return _columns(rows, {"fraction": "retained_fraction", "return_time_s": "return_time_s"})


def _paper_off(ctl: SSHController, noise_sd: float, seeds: Sequence[int]) -> Columns:
    from sshc.plants.kinematic import paper_hand

    g = ctl.synergy
    plant = paper_hand(noise_sd=noise_sd)
    normal = manifold_normal(g, paper.HALF_CLOSED)
    rows = run_paired_push_trials(ctl, plant, paper.off(g), normal, _seeds(4, seeds))
    return _columns(rows, {"fraction": "residual_fraction", "return_time_s": "return_time_s"})


def _paper_hold(ctl: SSHController, noise_sd: float, seeds: Sequence[int]) -> Columns:
    from sshc.plants.kinematic import paper_hand

    metric = partial(paper.hold_noise_metrics, g=ctl.synergy)
    return _columns(
        run_trials(ctl, paper_hand(noise_sd=noise_sd), paper.hold_noise(), metric, _seeds(5, seeds))
    )


def _paper_free(ctl: SSHController, noise_sd: float, seeds: Sequence[int]) -> Columns:
    from sshc.plants.kinematic import paper_hand

    metric = partial(paper.free_metrics, g=ctl.synergy)
    return _columns(run_trials(ctl, paper_hand(noise_sd=noise_sd), paper.free(), metric, _seeds(6, seeds)))


# --- the MPL hand (scenario ids as in sshc.scenarios.evaluate) -------------------------------


def _mpl_grasp(ctl: SSHController, noise_sd: float, seeds: Sequence[int]) -> Columns:
    task = _mpl_task()
    metric = partial(hands.grasp_metrics, task=task)
    return _columns(
        run_trials(ctl, task.plant(noise_sd=noise_sd), hands.grasp(task), metric, _seeds(11, seeds))
    )


def _mpl_release(ctl: SSHController, noise_sd: float, seeds: Sequence[int]) -> Columns:
    task = _mpl_task()
    plant = task.plant(noise_sd=noise_sd)
    out: Columns = {}
    for i, hold in enumerate(RELEASE_HOLD_TIMES):
        metric = partial(lambda traj, h: {"v": hands.release_latency(traj, task, h)}, h=hold)
        rows = run_trials(ctl, plant, hands.release(task, hold), metric, _seeds(12, seeds, i))
        out[f"latency_s_T{hold:g}"] = [r["v"] for r in rows]
    out["latency_s"] = _worst(out, list(out))
    return out


def _mpl_along(ctl: SSHController, noise_sd: float, seeds: Sequence[int]) -> Columns:
    task = _mpl_task()
    plant = task.plant(noise_sd=noise_sd)
    rows = run_paired_push_trials(
        ctl, plant, hands.along(task), hands.along_direction(task), _seeds(13, seeds)
    )
    return _columns(rows, {"fraction": "retained_fraction", "return_time_s": "return_time_s"})


def _mpl_off(ctl: SSHController, noise_sd: float, seeds: Sequence[int]) -> Columns:
    task = _mpl_task()
    plant = task.plant(noise_sd=noise_sd)
    normal = hands.interior_normal(task.synergy, task.hold_position)
    rows = run_paired_push_trials(ctl, plant, hands.off(task), normal, _seeds(14, seeds))
    return _columns(rows, {"fraction": "residual_fraction", "return_time_s": "return_time_s"})


def _mpl_hold(ctl: SSHController, noise_sd: float, seeds: Sequence[int]) -> Columns:
    task = _mpl_task()
    metric = partial(hands.hold_noise_metrics, task=task)
    scenario = hands.hold_noise(task)
    return _columns(run_trials(ctl, task.plant(noise_sd=noise_sd), scenario, metric, _seeds(15, seeds)))


Runner = Callable[[SSHController, float, Sequence[int]], Columns]

#: ``{hand: {scenario: runner}}``; each runner returns ``{metric: [value per seed]}``.
SCENARIOS: dict[str, dict[str, Runner]] = {
    "paper": {
        "fig5": _paper_fig5,
        "release": _paper_release,
        "along": _paper_along,
        "off": _paper_off,
        "hold_noise": _paper_hold,
        "free": _paper_free,
    },
    "mpl": {
        "grasp": _mpl_grasp,
        "release": _mpl_release,
        "along": _mpl_along,
        "off": _mpl_off,
        "hold_noise": _mpl_hold,
    },
}


def run_scenario(
    hand: str, scenario: str, config: ControllerConfig, seeds: Sequence[int], noise_sd: float
) -> Columns:
    """The per-trial metrics of ``scenario`` on ``hand`` for the SSHC ``config``, one batch over
    ``seeds``: ``{metric: [value per seed]}`` (NaN: an event that never happened).

    Raises
    ------
    ValueError
        An unknown hand or scenario (naming the ones known), or no seeds.
    """
    if hand not in SCENARIOS:
        raise ValueError(f"hand: unknown hand {hand!r}; known: {list(SCENARIOS)}")
    if scenario not in SCENARIOS[hand]:
        raise ValueError(
            f"scenario: {hand} hand has no scenario {scenario!r}; known: {list(SCENARIOS[hand])}"
        )
    if not seeds:
        raise ValueError("seeds: a cell needs at least one seed")
    return SCENARIOS[hand][scenario](_controller(hand, config, noise_sd), noise_sd, seeds)
