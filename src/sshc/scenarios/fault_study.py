"""The fault study, for any hand: each fault against the clean run of the same seed.

A :class:`FaultTask` says what the study needs of a hand (its model map, plant factory, base
scenarios with their metrics, the fault scenarios adapted to it and what its figures show);
:mod:`sshc.scenarios.fault_tasks` builds the task of the paper's hand and of the 20-joint hands.
Every fault is run on each base scenario with the same plant noise seed as the clean run, for the
project's default SSHC (``sshc``: fault handling and both restarts) and the filter alone
(``filter_alone``, which stops with ``ValueError`` on non-finite inputs: such runs count as
``crashed``).

Metrics per fault and controller (mean and ``_sd`` over trials): each base metric under the
fault, ``METRIC_clean`` and ``METRIC_change`` (faulty minus clean, per trial), then
``nonfinite_outputs`` and ``limit_violations`` (joint-command entries over every base run),
``motion_after_command_loss`` (command-stop fault only: the largest distance, in control-space
units, of the hand's actual position from where it was at the watchdog time, while the stream is
dead), ``injected`` (corrupted values), ``compared`` and the safe controller's fault counts.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from sshc._progress import ProgressFn, ticker
from sshc._validate import FloatArray, as_nonnegative_int, as_positive
from sshc.controllers.base import Controller
from sshc.controllers.sshc import SSHController, feature_set
from sshc.estimation.defaults import default_params
from sshc.features.faults import FaultHandling
from sshc.scenarios.faults import (
    FAULTS,
    CommandGlitches,
    CommandStop,
    FaultSpec,
    FaultyPlant,
    NaNRegion,
    NaNRegionSynergy,
    inject_commands,
)
from sshc.scenarios.simulate import Scenario, ScenarioPlant, Trajectory, simulate
from sshc.scenarios.trials import summarise, trial_seeds
from sshc.synergy.base import SynergyMap
from sshc.synergy.inverse import least_squares_inverse

__all__ = [
    "FAULT_CONTROLLERS",
    "STUDY_SETTINGS",
    "SUMMARY_COUNTS",
    "FaultBase",
    "FaultConfig",
    "FaultRun",
    "FaultTask",
    "FaultView",
    "Rows",
    "motion_after_loss",
    "run_fault_rows",
    "run_faults",
    "summarise_study",
]

FAULT_CONTROLLERS = ("sshc", "filter_alone")
SUMMARY_COUNTS = (
    "jumps_rejected",
    "joints_gated",
    "blocks_gated",
    "feedback_missing",
    "feedback_rejected",
    "stuck_samples",
    "commands_missing",
    "commands_rejected",
    "watchdog_trips",
    "hold_steps",
    "output_faults",
    "model_faults",
    "estimator_faults",
    "updates_skipped",
    "jitter_events",
)

#: Safety settings of the study: the defaults, plus stuck-sensor detection (the plants have
#: analogue noise, so a reading repeated bit for bit for 0.5 s means a stuck sensor).
STUDY_SETTINGS = FaultHandling(stuck_samples=25)


@dataclass(frozen=True)
class FaultBase:
    """A base scenario of the study: the clean and every faulty run of it are measured by
    ``metrics``; ``seed_id`` is the scenario id of its plant-noise seeds (shared with the hand's
    scenario study, so that the clean runs see that study's noise)."""

    name: str
    scenario: Scenario
    metrics: Callable[[Trajectory], dict[str, float]]
    seed_id: int


@dataclass(frozen=True)
class FaultView:
    """What a fault figure of a hand shows: ``joints`` (labelled ``labels``) with a reference line
    each (``references`` (N,), NaN for none, named ``reference_label``), the axis label, limits and
    the title's words for the hand."""

    joints: tuple[int, ...]
    labels: tuple[str, ...]
    references: FloatArray
    reference_label: str
    ylabel: str
    title: str
    ylim: tuple[float, float] | None = None


@dataclass(frozen=True)
class FaultTask:
    """A hand as the fault study runs it.

    Attributes
    ----------
    name : str
    synergy : SynergyMap
        The controllers' model of the hand (also what the output checks and the command-loss motion
        are measured with).
    plant : callable
        ``plant(noise_sd)``: a fresh scenario plant.
    bases : callable
        ``bases(hold_duration)``: the base scenarios; the first is the one the figures show.
    specs : tuple of FaultSpec
        The fault scenarios adapted to the hand (names, families and ids of :data:`FAULTS`).
    noise_sd, q_p_scale : float
        The hand's default feedback noise sd and the SSHC's ``q_p_scale``.
    view : FaultView
    """

    name: str
    synergy: SynergyMap
    plant: Callable[[float], ScenarioPlant]
    bases: Callable[[float], tuple[FaultBase, ...]]
    specs: tuple[FaultSpec, ...]
    noise_sd: float
    q_p_scale: float
    view: FaultView


@dataclass(frozen=True)
class FaultConfig:
    """Settings of a fault study; ``noise_sd`` and ``q_p_scale`` None take the task's
    (:meth:`resolved`), ``hold_duration`` is the length of the ``hold_noise`` base scenario, s."""

    seed: int = 0
    trials: int = 3
    noise_sd: float | None = None
    q_p_scale: float | None = None
    hold_duration: float = 10.0
    safe: FaultHandling = STUDY_SETTINGS
    controllers: tuple[str, ...] = FAULT_CONTROLLERS
    faults: tuple[str, ...] = tuple(f.name for f in FAULTS)

    def __post_init__(self) -> None:
        as_nonnegative_int("seed", self.seed)
        if as_nonnegative_int("trials", self.trials) < 1:
            raise ValueError(f"trials: must be >= 1, got {self.trials}")
        for name in ("noise_sd", "q_p_scale", "hold_duration"):
            if getattr(self, name) is not None:
                as_positive(name, getattr(self, name))
        unknown = set(self.controllers) - set(FAULT_CONTROLLERS)
        if unknown:
            raise ValueError(f"controllers: unknown {sorted(unknown)}; choose from {FAULT_CONTROLLERS}")
        names = {f.name for f in FAULTS}
        if set(self.faults) - names:
            raise ValueError(
                f"faults: unknown {sorted(set(self.faults) - names)}; choose from {sorted(names)}"
            )

    def resolved(self, task: FaultTask) -> tuple[float, float]:
        """``(noise_sd, q_p_scale)``: this config's, or the task's where None."""
        noise_sd = task.noise_sd if self.noise_sd is None else self.noise_sd
        return noise_sd, task.q_p_scale if self.q_p_scale is None else self.q_p_scale


@dataclass(frozen=True)
class FaultRun:
    """The first trial's runs of the safe SSHC (clean and faulty) in the first base scenario."""

    spec: FaultSpec
    clean: Trajectory
    faulty: Trajectory


Rows = dict[str, dict[str, list[dict[str, float]]]]


def _controller(name: str, g: SynergyMap, config: FaultConfig, task: FaultTask) -> Controller:
    noise_sd, q_p_scale = config.resolved(task)
    params = default_params(g, feedback_variance=noise_sd**2, q_p_scale=q_p_scale)
    return SSHController(params, features=feature_set(faults=config.safe) if name == "sshc" else ())


def _output_checks(traj: Trajectory, g: SynergyMap) -> dict[str, float]:
    q = traj.joint_command
    finite = np.isfinite(q)
    limits = g.joint_limits
    outside = finite & ((q < limits.lower) | (q > limits.upper))
    return {"nonfinite_outputs": float(np.count_nonzero(~finite)), "limit_violations": float(outside.sum())}


def motion_after_loss(traj: Trajectory, g: SynergyMap, stop: CommandStop, watchdog_s: float) -> float:
    """Largest control-space distance of the actual hand from its position at the watchdog time,
    from then until the command stream resumes."""
    t = traj.time
    k0 = int(np.flatnonzero(t >= stop.start + watchdog_s - 1e-9)[0])
    k1 = int(np.flatnonzero(t < stop.start + stop.duration - 1e-9)[-1])
    p = np.array([least_squares_inverse(g, q, np.zeros(g.n_controls)) for q in traj.actual[k0 : k1 + 1]])
    return float(np.max(np.linalg.norm(p - p[0], axis=1)))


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


def _record_run(
    row: dict[str, float],
    checks: dict[str, float],
    counts: dict[str, float],
    controller: Controller,
    traj: Trajectory | None,
    base_clean: dict[str, float],
    metrics: Callable[[Trajectory], dict[str, float]],
    g: SynergyMap,
) -> bool:
    """Add one faulty run's metrics, their clean values and changes to ``row``, its output checks to
    ``checks`` and the safe controller's fault counts to ``counts``; False if the run crashed
    (``traj`` is None), in which case its metrics and their clean values are NaN: the means over
    trials then compare the faulty and the clean runs on the same trials (``compared`` of them)."""
    if traj is None:
        row["crashed"] = 1.0
        row["compared"] = 0.0
        row |= dict.fromkeys(base_clean, float("nan")) | {f"{k}_clean": float("nan") for k in base_clean}
        row |= {f"{k}_change": float("nan") for k in base_clean}
        return False
    row.setdefault("compared", 1.0)
    values = metrics(traj)
    row |= values | {f"{k}_clean": base_clean[k] for k in values}
    row |= {f"{k}_change": values[k] - base_clean[k] for k in values}
    for key, value in _output_checks(traj, g).items():
        checks[key] += value
    report = getattr(controller, "summary", None)
    summary: dict[str, float] = report() if callable(report) else {}
    for key in SUMMARY_COUNTS:
        counts[key] += summary.get(key, 0.0)
    return True


def _finish_row(
    row: dict[str, float], checks: dict[str, float], counts: dict[str, float], name: str, fault: object
) -> dict[str, float]:
    """Close a controller's row: the command-loss motion (NaN where not measured), the output
    checks (NaN after a crash), and the fault counts of the safe controller."""
    if isinstance(fault, CommandStop):
        row.setdefault("motion_after_command_loss", float("nan"))
    row |= checks if not row["crashed"] else dict.fromkeys(checks, float("nan"))
    if name == "sshc":
        row |= counts
    return row


def _fault_row(
    task: FaultTask,
    spec: FaultSpec,
    name: str,
    config: FaultConfig,
    trial: int,
    clean: dict[str, Trajectory],
) -> tuple[dict[str, float], Trajectory | None]:
    g = task.synergy
    g_ctl: SynergyMap = NaNRegionSynergy(g, spec.fault) if isinstance(spec.fault, NaNRegion) else g
    controller = _controller(name, g_ctl, config, task)
    noise_sd, _ = config.resolved(task)
    row: dict[str, float] = {"crashed": 0.0, "injected": 0.0}
    checks = {"nonfinite_outputs": 0.0, "limit_violations": 0.0}
    counts = dict.fromkeys(SUMMARY_COUNTS, 0.0)
    shown = None
    for i, base in enumerate(task.bases(config.hold_duration)):
        fault_seed = [config.seed, 100 + spec.fault_id, base.seed_id, trial]
        scen, plant, injected = _faulty_inputs(spec, base.scenario, task.plant(noise_sd), fault_seed)
        traj = _run(controller, plant, scen, _plant_seed(config, base, trial))
        row["injected"] += injected + getattr(plant, "injected", 0)
        recorded = _record_run(
            row, checks, counts, controller, traj, base.metrics(clean[base.name]), base.metrics, g
        )
        if not recorded or traj is None:
            continue
        if i == 0:
            shown = traj
            if isinstance(spec.fault, CommandStop):
                row["motion_after_command_loss"] = motion_after_loss(
                    traj, g, spec.fault, config.safe.watchdog_s
                )
    return _finish_row(row, checks, counts, name, spec.fault), shown


def _plant_seed(config: FaultConfig, base: FaultBase, trial: int) -> list[int]:
    return trial_seeds(config.seed, base.seed_id, config.trials)[trial]


def summarise_study(rows: list[dict[str, float]]) -> dict[str, float]:
    """:func:`~sshc.scenarios.trials.summarise` of a controller's trials, with ``compared`` the
    number of trials (those that did not crash) that both the faulty and the clean means are over."""
    out = summarise(rows)
    out["compared"] = float(sum(r.get("compared", 0.0) for r in rows))
    out.pop("compared_sd", None)
    out.pop("compared_missing", None)
    return out


def run_fault_rows(
    task: FaultTask, config: FaultConfig, progress: ProgressFn | None = None
) -> tuple[Rows, list[FaultRun]]:
    """``{FAULT: {CONTROLLER: [per-trial metrics]}}`` on ``task``'s hand, and the first trial's runs
    (clean and faulty) of the safe SSHC in the first base scenario for each fault;
    ``progress(done, total, label)`` after each controller's trial."""
    tick = ticker(progress, len(config.controllers) * config.trials)
    specs = [s for s in task.specs if s.name in config.faults]
    rows: Rows = {s.name: {c: [] for c in config.controllers} for s in specs}
    runs: list[FaultRun] = []
    noise_sd, _ = config.resolved(task)
    bases = task.bases(config.hold_duration)
    for name in config.controllers:
        for trial in range(config.trials):
            clean: dict[str, Trajectory] = {}
            for base in bases:
                seed = np.random.default_rng(_plant_seed(config, base, trial))
                controller = _controller(name, task.synergy, config, task)
                clean[base.name] = simulate(controller, task.plant(noise_sd), base.scenario, seed)
            for spec in specs:
                row, shown = _fault_row(task, spec, name, config, trial, clean)
                rows[spec.name][name].append(row)
                if name == "sshc" and trial == 0 and shown is not None:
                    runs.append(FaultRun(spec, clean[bases[0].name], shown))
            tick(f"{name} trial {trial + 1}")
    return rows, runs


def run_faults(
    task: FaultTask, config: FaultConfig, progress: ProgressFn | None = None
) -> tuple[dict[str, dict[str, dict[str, float]]], list[FaultRun]]:
    """``{FAULT: {CONTROLLER: {METRIC: value}}}`` (mean and ``_sd`` over trials), and the runs of
    :func:`run_fault_rows` (``progress`` as there)."""
    rows, runs = run_fault_rows(task, config, progress)
    return {fault: {c: summarise_study(r) for c, r in per.items()} for fault, per in rows.items()}, runs
