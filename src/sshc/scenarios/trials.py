"""Seeded Monte Carlo trials of a scenario, and their summary (mean, sd) per metric."""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np

from sshc.controllers.base import Controller
from sshc.scenarios.pushes import retained_metrics, without_push
from sshc.scenarios.simulate import Scenario, ScenarioPlant, Trajectory, simulate

__all__ = ["run_paired_push_trials", "run_trials", "summarise", "trial_seeds"]


def trial_seeds(seed: int, scenario_id: int, trials: int, variant: int = 0) -> list[list[int]]:
    """One independent seed per trial of a scenario, shared by every controller run on it.

    Each is the entropy ``[seed, scenario_id, variant, trial]`` for ``numpy.random.default_rng``.
    """
    return [[seed, scenario_id, variant, t] for t in range(trials)]


def run_trials(
    controller: Controller,
    plant: ScenarioPlant,
    scenario: Scenario,
    metrics: Callable[[Trajectory], dict[str, float]],
    seeds: Sequence[Sequence[int]],
) -> list[dict[str, float]]:
    """``metrics`` of one closed-loop run per seed."""
    return [metrics(simulate(controller, plant, scenario, np.random.default_rng(s))) for s in seeds]


def run_paired_push_trials(
    controller: Controller,
    plant: ScenarioPlant,
    scenario: Scenario,
    direction: np.ndarray,
    seeds: Sequence[Sequence[int]],
) -> list[dict[str, float]]:
    """Push trials, each measured against the same seed's run without the push."""
    reference = without_push(scenario)
    rows = []
    for s in seeds:
        pushed = simulate(controller, plant, scenario, np.random.default_rng(s))
        still = simulate(controller, plant, reference, np.random.default_rng(s))
        rows.append(retained_metrics(pushed, scenario, direction, still))
    return rows


def summarise(rows: list[dict[str, float]]) -> dict[str, float]:
    """Mean and sample standard deviation of each metric over trials.

    NaN marks an event that never happened in a trial (a finger that never left the object):
    such trials are left out of the mean and counted in ``METRIC_missing``.
    """
    out: dict[str, float] = {}
    for key in rows[0]:
        values = np.array([r[key] for r in rows], dtype=np.float64)
        finite = values[np.isfinite(values)]
        out[key] = float(finite.mean()) if finite.size else float("nan")
        out[f"{key}_sd"] = float(finite.std(ddof=1)) if finite.size > 1 else 0.0
        if finite.size < values.size:
            out[f"{key}_missing"] = float(values.size - finite.size)
    return out
