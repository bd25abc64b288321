"""Every 20-joint scenario for every controller, several seeded trials: ``sshc evaluate``'s computation.

Computation only: figures live in :mod:`sshc.plotting.hands`, files and printing in :mod:`sshc.cli`.

Tuning for radians
------------------
``R_f`` is the feedback noise variance times I (``noise_sd**2``, 0.0025 rad^2 by default).
``Q_p`` is joint-isotropic (:func:`~sshc.estimation.defaults.joint_isotropic_position_noise`):
``Q_p = s (J^T J)^-1`` with ``s = q_p_scale * noise_sd**2 / 0.3``, so a push felt by many joints
and one felt by few yield alike, and the compliance time constant, set by ``s / R_f``, is the
paper's at every noise level and joint count. With the default ``q_p_scale = 3e-4`` and 0.05 rad
noise, ``s = 2.5e-6 rad^2`` per sample: the estimate may wander 1.6 mrad per sample (1.1 cm/s of
fingertip on a 10 cm finger) before the feedback pulls it back. ``Q_v`` and ``R_c`` are in
control-space units per second, as in the paper.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import asdict, dataclass, replace
from functools import partial

import numpy as np

from sshc._progress import ProgressFn, ticker
from sshc._validate import as_nonnegative_int, as_positive
from sshc.controllers.base import Controller
from sshc.controllers.sshc import SSHController, describe_features, feature_set
from sshc.estimation.defaults import DEFAULT_Q_V, DEFAULT_R_C, default_params
from sshc.estimation.model import SSHCParams
from sshc.features import FaultHandling, PushRestart, RestHold, StallRestart
from sshc.features.base import Feature
from sshc.features.sets import check_feature_switches
from sshc.plants.hands import DEFAULT_NOISE_SD
from sshc.scenarios import hands
from sshc.scenarios.hands import HAND_ADAPTIVE_Q_P_SCALE, HAND_Q_P_SCALE, HandTask
from sshc.scenarios.limits import limit_metrics, limit_push
from sshc.scenarios.oracle import ContactOracle
from sshc.scenarios.simulate import ScenarioPlant, Trajectory, simulate
from sshc.scenarios.study import (
    CONTROLLERS,
    make_controller,
    metrics_table,
    push_trial_set,
    release_trial_set,
    trial_set,
)
from sshc.scenarios.trials import trial_seeds
from sshc.synergy.base import SynergyMap
from sshc.synergy.limited import JointLimitedSynergy

__all__ = [
    "CONTROLLERS",
    "SCENARIOS",
    "EvaluateConfig",
    "grasp_trajectories",
    "limit_variants",
    "make_controllers",
    "oracle_release",
    "run_evaluation",
]

SCENARIOS = ("grasp", "release", "along", "off", "hold_noise", "limits")
_SCENARIO_IDS = {name: 11 + i for i, name in enumerate(SCENARIOS)}


@dataclass(frozen=True)
class EvaluateConfig:
    """Settings of one evaluation; all of them go into ``metrics.json``.

    ``noise_sd`` is the plant's feedback noise sd in radians; the SSHC's ``R_f`` is its square.
    ``release_hold_times`` are the closing-command durations after contact of the release
    scenario: ``latency_s`` (:func:`~sshc.scenarios.hands.release_latency`) is the worst of them,
    NaN if a trial never released, and ``joint_latency_s`` the same for
    :func:`~sshc.scenarios.hands.joint_release_latency`. ``hold_duration`` is the noise-only hold, s.
    ``stall_restart``: both SSHCs restart from their stall posteriors when the command reverses
    (:mod:`sshc.features.stall`); ``rest_hold``: the rest model holds a resting hand
    (:mod:`sshc.features.rest`; on); ``push_restart``: a test at rest restarts where it finds the
    hand moved (:mod:`sshc.features.push`; off, the default before the rest model).
    """

    seed: int = 0
    trials: int = 5
    noise_sd: float = DEFAULT_NOISE_SD
    q_p_scale: float = HAND_Q_P_SCALE
    adaptive_q_p_scale: float = HAND_ADAPTIVE_Q_P_SCALE
    q_v: float = DEFAULT_Q_V
    r_c: float = DEFAULT_R_C
    inverse_cutoff_hz: float = 1.0
    fault_handling: bool | FaultHandling = True
    stall_restart: bool | StallRestart = True
    push_restart: bool | PushRestart = False
    rest_hold: bool | RestHold = True
    release_hold_times: tuple[float, ...] = (0.5, 1.0, 2.0, 4.0)
    hold_duration: float = 10.0

    def __post_init__(self) -> None:
        as_nonnegative_int("seed", self.seed)
        if as_nonnegative_int("trials", self.trials) < 1:
            raise ValueError("trials: must be >= 1")
        for name in (
            "noise_sd",
            "q_p_scale",
            "adaptive_q_p_scale",
            "q_v",
            "r_c",
            "inverse_cutoff_hz",
            "hold_duration",
        ):
            as_positive(name, getattr(self, name))
        check_feature_switches(self)
        if not self.release_hold_times or any(t <= 0 for t in self.release_hold_times):
            raise ValueError("release_hold_times: needs at least one positive duration")

    def as_dict(self) -> dict[str, object]:
        out = asdict(self)
        out["release_hold_times"] = list(self.release_hold_times)
        # The features each SSHC runs with (what make_controllers builds for any task).
        out["features"] = {
            "sshc": describe_features(_features(self, False)),
            "sshc_adaptive": describe_features(_features(self, True)),
        }
        return out


def _sshc_params(
    g: SynergyMap, config: EvaluateConfig, *, adaptive: bool = False, raw: bool = False
) -> SSHCParams:
    return default_params(
        g,
        feedback_variance=config.noise_sd**2,
        q_p_scale=config.adaptive_q_p_scale if adaptive else config.q_p_scale,
        q_v=config.q_v,
        r_c=config.r_c,
        respect_joint_limits=not raw,
    )


def _features(config: EvaluateConfig, adaptive: bool) -> tuple[Feature, ...]:
    return feature_set(
        faults=config.fault_handling,
        stall=config.stall_restart,
        push=config.push_restart,
        rest=config.rest_hold,
        adaptive=adaptive,
    )


def make_controllers(task: HandTask, config: EvaluateConfig) -> dict[str, Controller]:
    """The SSHC (:func:`~sshc.estimation.defaults.default_params`; fixed ``Q`` as in the paper, and
    with adaptive ``Q_p``; both with the stall and push restarts unless switched off in ``config``)
    and both baselines, in the order of :data:`CONTROLLERS`, all on the
    joint-limited map
    (:class:`~sshc.synergy.limited.JointLimitedSynergy`) of the task: what the hand can show.
    Inverse feedback is the box-clipped variant
    (:class:`~sshc.controllers.inverse_feedback.InverseFeedbackController` with ``clip_to_box``)."""
    g = JointLimitedSynergy(task.synergy)
    return {
        name: make_controller(
            name,
            g,
            params=lambda adaptive: _sshc_params(g, config, adaptive=adaptive),
            features=lambda adaptive: _features(config, adaptive),
            cutoff_hz=config.inverse_cutoff_hz,
            clip_to_box=True,
        )
        for name in CONTROLLERS
    }


def _seeds(config: EvaluateConfig, scenario: str, variant: int = 0) -> list[list[int]]:
    return trial_seeds(config.seed, _SCENARIO_IDS[scenario], config.trials, variant)


def _latency(traj: Trajectory, task: HandTask, hold_s: float) -> dict[str, float]:
    return {
        f"latency_s_T{hold_s:g}": hands.release_latency(traj, task, hold_s),
        f"joint_latency_s_T{hold_s:g}": hands.joint_release_latency(traj, task, hold_s),
    }


def _controller_metrics(
    task: HandTask,
    config: EvaluateConfig,
    controller: Controller,
    tick: Callable[[str], None] = lambda label: None,
) -> dict[str, dict[str, float]]:
    out = _Ticking(tick, type(controller).__name__)
    plant = task.plant(noise_sd=config.noise_sd)
    grasp_metric = partial(hands.grasp_metrics, task=task)
    out["grasp"] = trial_set(controller, plant, hands.grasp(task), grasp_metric, _seeds(config, "grasp"))
    out["release"] = _release(task, config, controller, plant)
    along = hands.along(task)
    d_along = hands.along_direction(task)
    names = {"return_time_s": "return_time_s", "fraction": "retained_fraction"}
    out["along"] = push_trial_set(controller, plant, along, d_along, _seeds(config, "along"), names)
    off = hands.off(task)
    normal = hands.interior_normal(task.synergy, task.hold_position)
    names = {"return_time_s": "return_time_s", "fraction": "residual_fraction"}
    out["off"] = push_trial_set(controller, plant, off, normal, _seeds(config, "off"), names)
    hold_metric = partial(hands.hold_noise_metrics, task=task)
    still = hands.hold_noise(task, config.hold_duration)
    out["hold_noise"] = trial_set(controller, plant, still, hold_metric, _seeds(config, "hold_noise"))
    limit = limit_push(task)
    limit_metric = partial(limit_metrics, task=task)
    out["limits"] = trial_set(controller, plant, limit, limit_metric, _seeds(config, "limits"))
    return dict(out)


class _Ticking(dict[str, dict[str, float]]):
    """A result dictionary that reports each scenario stored in it to ``tick``."""

    def __init__(self, tick: Callable[[str], None], who: str) -> None:
        super().__init__()
        self._tick, self._who = tick, who

    def __setitem__(self, key: str, value: dict[str, float]) -> None:
        super().__setitem__(key, value)
        self._tick(f"{self._who} {key}")


def _release(
    task: HandTask, config: EvaluateConfig, controller: Controller, plant: ScenarioPlant
) -> dict[str, float]:
    return release_trial_set(
        controller,
        plant,
        config.release_hold_times,
        partial(hands.release, task),
        lambda traj, hold: _latency(traj, task, hold),
        lambda i: _seeds(config, "release", i),
        worst=("latency_s", "joint_latency_s"),
    )


def oracle_release(task: HandTask, config: EvaluateConfig) -> dict[str, float]:
    """The release scenario for :class:`~sshc.scenarios.oracle.ContactOracle`: the latency a
    controller that knew the object's position exactly would have (the plant's own share)."""
    oracle = ContactOracle(
        JointLimitedSynergy(task.synergy), task.open_position, task.path_velocity, task.release_fraction
    )
    return _release(task, config, oracle, task.plant(noise_sd=config.noise_sd))


def run_evaluation(
    task: HandTask, config: EvaluateConfig, progress: ProgressFn | None = None
) -> dict[str, dict[str, dict[str, float]]]:
    """``{SCENARIO: {CONTROLLER: {METRIC: value}}}``, mean and ``_sd`` over ``config.trials`` trials.

    Scenarios: ``grasp`` (object stops the stopped joints early), ``release``, ``along`` and
    ``off`` (paired push trials), ``hold_noise`` and ``limits`` (:mod:`sshc.scenarios.limits`).
    ``release`` also lists ``contact_oracle`` (:func:`oracle_release`), the reference latency.
    ``progress(done, total, label)`` is called after each controller's scenario (none by default).
    """
    controllers = make_controllers(task, config)
    tick = ticker(progress, len(controllers) * len(SCENARIOS) + 2)
    per = {name: _controller_metrics(task, config, c, tick) for name, c in controllers.items()}
    out = metrics_table(per)
    out["limits"] |= limit_variants(task, config)
    tick("limit variants")
    out["release"]["contact_oracle"] = oracle_release(task, config)
    tick("contact_oracle")
    return out


def limit_variants(task: HandTask, config: EvaluateConfig) -> dict[str, dict[str, float]]:
    """The ``limits`` scenario for two SSHC variants that document the joint-limit handling.

    ``sshc_raw_model``: the SSHC whose measurement model is the raw G (a joint at its limit reads
    as an object); ``sshc_unconstrained``: ``constrain_to_box=False`` (the estimate may leave the
    control box). Both run without the stall restart, so that they show the filter's own handling.
    """
    raw = _sshc_params(task.synergy, config, raw=True)
    free = replace(_sshc_params(JointLimitedSynergy(task.synergy), config), constrain_to_box=False)
    plant = task.plant(noise_sd=config.noise_sd)
    metric = partial(limit_metrics, task=task)
    scenario = limit_push(task)
    return {
        name: trial_set(SSHController(params, features=()), plant, scenario, metric, _seeds(config, "limits"))
        for name, params in (("sshc_raw_model", raw), ("sshc_unconstrained", free))
    }


def grasp_trajectories(task: HandTask, config: EvaluateConfig) -> dict[str, Trajectory]:
    """The first grasp trial of each controller, for the figure."""
    plant = task.plant(noise_sd=config.noise_sd)
    first = _seeds(config, "grasp")[0]
    return {
        name: simulate(ctl, plant, hands.grasp(task), np.random.default_rng(first))
        for name, ctl in make_controllers(task, config).items()
    }
