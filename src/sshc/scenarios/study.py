"""The parts every scenario study shares: its controllers, its trial sets and its metrics table.

A study (``sshc reproduce`` on the paper's hand, ``sshc evaluate`` on the 20-joint hands, ``sshc
sim`` on the MuJoCo hands) is a task (a hand: its map, a plant factory and its scenario
definitions) run by the same pieces:

- :func:`make_controller`: the SSHC (fixed or adaptive ``Q_p``, with the features the study picks)
  and both baselines, by name (:data:`CONTROLLERS`);
- :func:`trial_set`, :func:`push_trial_set`, :func:`release_trial_set`: the seeded trials of one
  scenario definition (batched where the controller and plant allow), summarised over trials;
- :func:`metrics_table`: ``{SCENARIO: {CONTROLLER: {METRIC: value}}}``, the shape of every
  ``metrics.json``.

What it is not: the scenario definitions themselves (:mod:`sshc.scenarios.paper`,
:mod:`sshc.scenarios.hands`, :mod:`sshc.sim.scenarios`) or a closed loop
(:mod:`sshc.scenarios.simulate`, :mod:`sshc.scenarios.batched`).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from functools import partial

from sshc._validate import FloatArray
from sshc.controllers.base import Controller
from sshc.controllers.integrator import IntegratorController
from sshc.controllers.inverse_feedback import InverseFeedbackController
from sshc.controllers.sshc import SSHController
from sshc.estimation.model import SSHCParams
from sshc.features.base import Feature
from sshc.scenarios.simulate import Scenario, ScenarioPlant, Trajectory
from sshc.scenarios.trials import run_paired_push_trials, run_trials, summarise, worst_of
from sshc.synergy.base import SynergyMap

__all__ = [
    "CONTROLLERS",
    "make_controller",
    "metrics_table",
    "push_trial_set",
    "release_trial_set",
    "renamed",
    "trial_set",
]

#: Every controller a study can run: the SSHC with fixed ``Q`` (as in the paper) and with
#: adaptive ``Q_p``, the integrator and inverse feedback.
CONTROLLERS = ("sshc", "sshc_adaptive", "integrator", "inverse_feedback")

Seeds = Sequence[Sequence[int]]
Metric = Callable[[Trajectory], dict[str, float]]


def make_controller(
    name: str,
    synergy: SynergyMap,
    *,
    params: Callable[[bool], SSHCParams],
    features: Callable[[bool], Sequence[Feature]] | None = None,
    cutoff_hz: float = 2.0,
    clip_to_box: bool = False,
    dt: float = 0.02,
) -> Controller:
    """One of :data:`CONTROLLERS` on ``synergy``.

    ``params(adaptive)`` and ``features(adaptive)`` build the SSHC (``features`` None: the
    project's default features); ``cutoff_hz`` and ``clip_to_box`` set inverse feedback, ``dt``
    both baselines.
    """
    if name in ("sshc", "sshc_adaptive"):
        adaptive = name == "sshc_adaptive"
        if features is None:
            return SSHController(params(adaptive))
        return SSHController(params(adaptive), features=features(adaptive))
    if name == "integrator":
        return IntegratorController(synergy, dt=dt)
    if name == "inverse_feedback":
        return InverseFeedbackController(synergy, dt=dt, cutoff_hz=cutoff_hz, clip_to_box=clip_to_box)
    raise ValueError(f"controller: expected one of {CONTROLLERS}, got {name!r}")


def trial_set(
    controller: Controller, plant: ScenarioPlant, scenario: Scenario, metric: Metric, seeds: Seeds
) -> dict[str, float]:
    """``metric`` over one trial per seed of ``scenario``, mean, ``_sd`` and ``_missing``."""
    return summarise(run_trials(controller, plant, scenario, metric, seeds))


def renamed(summary: Mapping[str, float], names: Mapping[str, str]) -> dict[str, float]:
    """Keep the metrics in ``names`` (and their ``_sd`` / ``_missing``) under their new names, in
    the order of ``names``."""
    out = {}
    for old, new in names.items():
        for suffix in ("", "_sd", "_missing"):
            if old + suffix in summary:
                out[new + suffix] = summary[old + suffix]
    return out


def push_trial_set(
    controller: Controller,
    plant: ScenarioPlant,
    scenario: Scenario,
    direction: FloatArray,
    seeds: Seeds,
    names: Mapping[str, str],
) -> dict[str, float]:
    """Paired push trials (each against the same seed's run without the push), summarised, their
    ``fraction`` and ``return_time_s`` kept under ``names``."""
    return renamed(summarise(run_paired_push_trials(controller, plant, scenario, direction, seeds)), names)


def release_trial_set(
    controller: Controller,
    plant: ScenarioPlant,
    hold_times: Sequence[float],
    scenario: Callable[[float], Scenario],
    metric: Callable[[Trajectory, float], dict[str, float]],
    seeds: Callable[[int], Seeds],
    worst: Sequence[str] = ("latency_s",),
) -> dict[str, float]:
    """The release scenario at every hold time ``T`` (``scenario(T)``, measured by
    ``metric(traj, T)``, seeded by ``seeds(i)`` for the i-th), summarised; then for each name in
    ``worst`` the worst of its ``NAME_T{T}`` (NaN if a trial never released:
    :func:`~sshc.scenarios.trials.worst_of`)."""
    out: dict[str, float] = {}
    for i, hold in enumerate(hold_times):
        out |= trial_set(controller, plant, scenario(hold), partial(_at, metric, hold), seeds(i))
    for name in worst:
        out[name] = worst_of(out, [f"{name}_T{h:g}" for h in hold_times])
    return out


def _at(
    metric: Callable[[Trajectory, float], dict[str, float]], hold: float, traj: Trajectory
) -> dict[str, float]:
    return metric(traj, hold)


def metrics_table(
    per_controller: Mapping[str, Mapping[str, dict[str, float]]],
) -> dict[str, dict[str, dict[str, float]]]:
    """``{SCENARIO: {CONTROLLER: metrics}}`` from ``{CONTROLLER: {SCENARIO: metrics}}`` (the
    scenarios of the first controller, in its order)."""
    if not per_controller:
        return {}
    scenarios = list(next(iter(per_controller.values())))
    return {s: {name: dict(per_controller[name][s]) for name in per_controller} for s in scenarios}
