"""Seeded Monte Carlo trials of a scenario, and their summary (mean, sd) per metric.

The trials of one controller on one scenario run together as one batch
(:func:`~sshc.scenarios.batched.batched_trajectories`) whenever the controller and plant have
batched versions (the paper's kinematic hand with the SSHC and both baselines); otherwise, and with
``batched=False`` (the reference), one :func:`~sshc.scenarios.simulate.simulate` per seed. Both give
the same trajectories to rounding, so the same metrics.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np

from sshc.controllers.base import Controller
from sshc.scenarios.batched import batched_trajectories
from sshc.scenarios.pushes import retained_metrics, without_push
from sshc.scenarios.simulate import Scenario, ScenarioPlant, Trajectory, simulate

__all__ = ["run_paired_push_trials", "run_trials", "summarise", "trial_seeds", "worst_of"]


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
    *,
    batched: bool = True,
) -> list[dict[str, float]]:
    """``metrics`` of one closed-loop run per seed (all runs in one batch when possible)."""
    trajectories = batched_trajectories(controller, plant, scenario, seeds) if batched else None
    if trajectories is None:
        trajectories = [simulate(controller, plant, scenario, np.random.default_rng(s)) for s in seeds]
    return [metrics(t) for t in trajectories]


def run_paired_push_trials(
    controller: Controller,
    plant: ScenarioPlant,
    scenario: Scenario,
    direction: np.ndarray,
    seeds: Sequence[Sequence[int]],
    *,
    batched: bool = True,
) -> list[dict[str, float]]:
    """Push trials, each measured against the same seed's run without the push.

    Batched, the pushed runs and their references are one batch of ``2 len(seeds)`` members.
    """
    b = len(seeds)
    both = None
    if batched:
        pushed_mask = np.arange(2 * b) < b
        both = batched_trajectories(controller, plant, scenario, [*seeds, *seeds], pushed=pushed_mask)
    if both is None:
        reference = without_push(scenario)
        both = [simulate(controller, plant, scenario, np.random.default_rng(s)) for s in seeds]
        both += [simulate(controller, plant, reference, np.random.default_rng(s)) for s in seeds]
    return [retained_metrics(both[i], scenario, direction, both[b + i]) for i in range(b)]


def summarise(rows: list[dict[str, float]]) -> dict[str, float]:
    """Mean and sample standard deviation of each metric over trials.

    NaN marks an event that never happened in a trial (a finger that never left the object):
    such trials are left out of the mean and counted in ``METRIC_missing``, which every metric has
    (0 when every trial had its event). A metric that no trial had is NaN (``null`` in JSON).
    """
    out: dict[str, float] = {}
    for key in rows[0]:
        values = np.array([r[key] for r in rows], dtype=np.float64)
        finite = values[np.isfinite(values)]
        out[key] = float(finite.mean()) if finite.size else float("nan")
        out[f"{key}_sd"] = float(finite.std(ddof=1)) if finite.size > 1 else 0.0
        out[f"{key}_missing"] = float(values.size - finite.size)
    return out


def worst_of(summary: dict[str, float], keys: list[str]) -> float:
    """The largest of the summarised means ``summary[key]``, or NaN if any trial of any of them
    missed its event (``KEY_missing``, or no finite trial at all): a latency averaged over the
    trials that did release must not stand for a run in which one never did."""
    values = [summary[k] for k in keys]
    if any(summary.get(f"{k}_missing", 0.0) > 0 for k in keys) or not all(np.isfinite(values)):
        return float("nan")
    return float(max(values))
