"""The fault scenarios on a 20-joint hand (MPL ROC space or human-hand eigengrasps), in radians.

The same faults as :data:`~sshc.scenarios.faults.FAULTS`, adapted to a
:class:`~sshc.scenarios.hands.HandTask` by :func:`hand_fault_specs`, each run against the clean
run of the same seed on two base scenarios of :mod:`sshc.scenarios.hands`: ``grasp`` (the 20-joint
grasp metrics) and ``hold_noise`` (``drift_rms``, ``jitter_rms``). The controllers model the hand
with the joint-limited map (:class:`~sshc.synergy.limited.JointLimitedSynergy`) and the
evaluation's tuning (:data:`~sshc.scenarios.evaluate.HAND_Q_P_SCALE`, ``R_f`` = noise variance),
as ``sshc evaluate`` does.

Adaptations to radians and to the hand:

* spikes are :data:`HAND_SPIKE_RAD` = +2 rad (40 noise sd at 0.05 rad, beyond most joints' whole
  range): as gross an outlier as the paper's +5 at its sd 0.548;
* the dead joint is the first joint the grasp object stops (``INDEX_MCP`` in both hands), 1.5-3.5 s;
  the stuck sensor is ``RING_MCP`` (a free flexion joint), stuck from 1.0 s, during closure;
* G is NaN on coordinate 0 between path fractions 0.15 and 0.25 (crossed during closure, before
  the contact at 0.35; the hold posture lies outside it).

The metrics and their names are those of :mod:`sshc.scenarios.fault_trials` (``METRIC``,
``METRIC_clean``, ``METRIC_change``, ``nonfinite_outputs``, ``limit_violations``,
``motion_after_command_loss``, ``injected``, ``crashed`` and the safe controller's fault counts).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from functools import partial

import numpy as np

from sshc._progress import ProgressFn, ticker
from sshc._validate import as_nonnegative_int, as_positive
from sshc.controllers.base import Controller
from sshc.controllers.sshc import SSHController, feature_set
from sshc.estimation.defaults import default_params
from sshc.features.faults import FaultHandling
from sshc.plants.hands import DEFAULT_NOISE_SD
from sshc.scenarios import hands
from sshc.scenarios.evaluate import HAND_Q_P_SCALE
from sshc.scenarios.fault_trials import (
    FAULT_CONTROLLERS,
    STUDY_SETTINGS,
    SUMMARY_COUNTS,
    FaultRun,
    Rows,
    finish_row,
    motion_after_loss,
    record_run,
    summarise_study,
)
from sshc.scenarios.faults import (
    FAULTS,
    Blackout,
    CommandGlitches,
    CommandStop,
    DeadJoint,
    Dropouts,
    Fault,
    FaultSpec,
    FaultyPlant,
    NaNRegion,
    NaNRegionSynergy,
    Spikes,
    StuckSensor,
    inject_commands,
)
from sshc.scenarios.hands import HandTask
from sshc.scenarios.simulate import Scenario, ScenarioPlant, Trajectory, simulate
from sshc.scenarios.trials import trial_seeds
from sshc.synergy.base import SynergyMap
from sshc.synergy.limited import JointLimitedSynergy

__all__ = [
    "HAND_SPIKE_RAD",
    "STUCK_JOINT",
    "HandFaultConfig",
    "hand_fault_specs",
    "run_hand_fault_rows",
    "run_hand_faults",
]

#: Size of a feedback spike on the 20-joint hands, radians.
HAND_SPIKE_RAD = 2.0
#: The joint whose sensor sticks (``RING_MCP`` in both hands' joint orders).
STUCK_JOINT = 9
#: Path fractions between which G is NaN (on coordinate 0).
NAN_PATH_FRACTIONS = (0.15, 0.25)
#: Scenario ids of the plant-noise seeds, shared with :mod:`sshc.scenarios.evaluate` (grasp 11,
#: hold_noise 15), so the clean runs see the evaluation's noise.
_BASE_IDS = {"grasp": 11, "hold_noise": 15}
_BASES = ("grasp", "hold_noise")


@dataclass(frozen=True)
class HandFaultConfig:
    """Settings of a fault study on a 20-joint hand.

    ``noise_sd`` is the plant's feedback noise sd (rad), ``R_f`` its square; ``hold_duration`` the
    length of the ``hold_noise`` base scenario, s.
    """

    seed: int = 0
    trials: int = 3
    noise_sd: float = DEFAULT_NOISE_SD
    q_p_scale: float = HAND_Q_P_SCALE
    hold_duration: float = 10.0
    safe: FaultHandling = STUDY_SETTINGS
    controllers: tuple[str, ...] = FAULT_CONTROLLERS
    faults: tuple[str, ...] = tuple(f.name for f in FAULTS)

    def __post_init__(self) -> None:
        as_nonnegative_int("seed", self.seed)
        if as_nonnegative_int("trials", self.trials) < 1:
            raise ValueError(f"trials: must be >= 1, got {self.trials}")
        for name in ("noise_sd", "q_p_scale", "hold_duration"):
            as_positive(name, getattr(self, name))
        unknown = set(self.controllers) - set(FAULT_CONTROLLERS)
        if unknown:
            raise ValueError(f"controllers: unknown {sorted(unknown)}; choose from {FAULT_CONTROLLERS}")
        names = {f.name for f in FAULTS}
        if set(self.faults) - names:
            raise ValueError(
                f"faults: unknown {sorted(set(self.faults) - names)}; choose from {sorted(names)}"
            )


def hand_fault_specs(task: HandTask) -> tuple[FaultSpec, ...]:
    """The fault scenarios of :data:`~sshc.scenarios.faults.FAULTS` (same names, families and ids)
    adapted to ``task`` (see the module notes)."""
    a, b = (task.path(s)[0] for s in NAN_PATH_FRACTIONS)
    m = task.synergy.n_controls
    lower, upper = np.full(m, -np.inf), np.full(m, np.inf)
    lower[0], upper[0] = min(a, b), max(a, b)
    adapted: dict[str, Fault] = {
        "dropout_30pct": Dropouts(0.3),
        "blackout_200ms": Blackout(1.0, 0.2),
        "dead_joint_2s": DeadJoint(task.stopped_joints[0], 1.5, 2.0),
        "spikes_1pct": Spikes(0.01, HAND_SPIKE_RAD),
        "stuck_sensor": StuckSensor(STUCK_JOINT, 1.0),
        "command_glitches": CommandGlitches(),
        "command_stop_1s": CommandStop(1.0, 1.0),
        "g_nan_region": NaNRegion(tuple(lower.tolist()), tuple(upper.tolist())),
    }
    return tuple(FaultSpec(s.name, s.family, adapted[s.name], s.fault_id) for s in FAULTS)


def _model_map(task: HandTask) -> SynergyMap:
    return JointLimitedSynergy(task.synergy)


def _controller(name: str, g: SynergyMap, config: HandFaultConfig) -> Controller:
    params = default_params(g, feedback_variance=config.noise_sd**2, q_p_scale=config.q_p_scale)
    return SSHController(params, features=feature_set(faults=config.safe) if name == "sshc" else ())


def _base(
    task: HandTask, base: str, config: HandFaultConfig
) -> tuple[Scenario, Callable[[Trajectory], dict[str, float]]]:
    if base == "grasp":
        return hands.grasp(task), partial(hands.grasp_metrics, task=task)
    return hands.hold_noise(task, config.hold_duration), partial(hands.hold_noise_metrics, task=task)


def _output_checks(traj: Trajectory, g: SynergyMap) -> dict[str, float]:
    q = traj.joint_command
    finite = np.isfinite(q)
    limits = g.joint_limits
    outside = finite & ((q < limits.lower) | (q > limits.upper))
    return {"nonfinite_outputs": float(np.count_nonzero(~finite)), "limit_violations": float(outside.sum())}


def _faulty_inputs(
    spec: FaultSpec, scenario: Scenario, plant: ScenarioPlant, seed: list[int]
) -> tuple[Scenario, ScenarioPlant, int]:
    fault = spec.fault
    if isinstance(fault, CommandGlitches | CommandStop):
        faulty, count = inject_commands(scenario, fault, np.random.default_rng(seed))
        return faulty, plant, count
    if isinstance(fault, NaNRegion):
        return scenario, plant, 0
    return scenario, FaultyPlant(plant, fault, seed), 0


def _run(
    controller: Controller, plant: ScenarioPlant, scenario: Scenario, seed: list[int]
) -> Trajectory | None:
    try:
        return simulate(controller, plant, scenario, np.random.default_rng(seed))
    except ValueError:
        return None


def _plant_seed(config: HandFaultConfig, base: str, trial: int) -> list[int]:
    return trial_seeds(config.seed, _BASE_IDS[base], config.trials)[trial]


def _fault_row(
    task: HandTask,
    spec: FaultSpec,
    name: str,
    config: HandFaultConfig,
    trial: int,
    clean: dict[str, Trajectory],
) -> tuple[dict[str, float], Trajectory | None]:
    g = _model_map(task)
    g_ctl: SynergyMap = NaNRegionSynergy(g, spec.fault) if isinstance(spec.fault, NaNRegion) else g
    controller = _controller(name, g_ctl, config)
    row: dict[str, float] = {"crashed": 0.0, "injected": 0.0}
    checks = {"nonfinite_outputs": 0.0, "limit_violations": 0.0}
    counts = dict.fromkeys(SUMMARY_COUNTS, 0.0)
    grasp_traj = None
    for base in _BASES:
        scenario, metric = _base(task, base, config)
        fault_seed = [config.seed, 100 + spec.fault_id, _BASE_IDS[base], trial]
        scen, plant, injected = _faulty_inputs(
            spec, scenario, task.plant(noise_sd=config.noise_sd), fault_seed
        )
        traj = _run(controller, plant, scen, _plant_seed(config, base, trial))
        row["injected"] += injected + getattr(plant, "injected", 0)
        if (
            not record_run(row, checks, counts, controller, traj, metric(clean[base]), metric, g)
            or traj is None
        ):
            continue
        if base == "grasp":
            grasp_traj = traj
            if isinstance(spec.fault, CommandStop):
                row["motion_after_command_loss"] = motion_after_loss(
                    traj, g, spec.fault, config.safe.watchdog_s
                )
    return finish_row(row, checks, counts, name, spec.fault), grasp_traj


def run_hand_fault_rows(
    task: HandTask, config: HandFaultConfig, progress: ProgressFn | None = None
) -> tuple[Rows, list[FaultRun]]:
    """``{FAULT: {CONTROLLER: [per-trial metrics]}}`` on ``task``'s hand, and the first trial's
    grasp runs (clean and faulty) of the safe SSHC for each fault; ``progress(done, total, label)``
    after each controller's trial."""
    tick = ticker(progress, len(config.controllers) * config.trials)
    specs = [s for s in hand_fault_specs(task) if s.name in config.faults]
    rows: Rows = {s.name: {c: [] for c in config.controllers} for s in specs}
    runs: list[FaultRun] = []
    g = _model_map(task)
    for name in config.controllers:
        for trial in range(config.trials):
            clean: dict[str, Trajectory] = {}
            for base in _BASES:
                scenario, _ = _base(task, base, config)
                seed = np.random.default_rng(_plant_seed(config, base, trial))
                plant = task.plant(noise_sd=config.noise_sd)
                clean[base] = simulate(_controller(name, g, config), plant, scenario, seed)
            for spec in specs:
                row, grasp_traj = _fault_row(task, spec, name, config, trial, clean)
                rows[spec.name][name].append(row)
                if name == "sshc" and trial == 0 and grasp_traj is not None:
                    runs.append(FaultRun(spec, clean["grasp"], grasp_traj))
            tick(f"{name} trial {trial + 1}")
    return rows, runs


def run_hand_faults(
    task: HandTask, config: HandFaultConfig, progress: ProgressFn | None = None
) -> tuple[dict[str, dict[str, dict[str, float]]], list[FaultRun]]:
    """``{FAULT: {CONTROLLER: {METRIC: value}}}`` (mean and ``_sd`` over trials), and the runs of
    :func:`run_hand_fault_rows` (``progress`` as there)."""
    rows, runs = run_hand_fault_rows(task, config, progress)
    return {fault: {c: summarise_study(r) for c, r in per.items()} for fault, per in rows.items()}, runs
