"""The fault scenarios on the paper's hand: each fault against the clean run of the same seed.

Every fault of :data:`~sshc.scenarios.faults.FAULTS` is run on two base scenarios of the paper,
``fig5`` (grasp metrics) and ``hold_noise`` (``drift_rms``, ``jitter_rms``), with the same plant
noise seed as the clean run, for the project's default SSHC (``sshc``: fault handling and both
restarts) and the filter alone (``filter_alone``, which stops with ``ValueError`` on non-finite
inputs: such runs count as ``crashed``).

Metrics per fault and controller (mean and ``_sd`` over trials): each core metric under the
fault, ``METRIC_clean`` and ``METRIC_change`` (faulty minus clean, per trial), then
``nonfinite_outputs`` and ``limit_violations`` (joint-command entries over both runs),
``motion_after_command_loss`` (command-stop fault only: the largest distance, in control-space
units, of the hand's actual position from where it was at the watchdog time, while the stream is
dead), ``injected`` (corrupted values) and the controller's fault counts.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from functools import partial

import numpy as np

from sshc._progress import ProgressFn, ticker
from sshc.controllers.base import Controller
from sshc.controllers.sshc import SSHController, feature_set
from sshc.estimation.defaults import default_params
from sshc.features.faults import FaultHandling
from sshc.plants.kinematic import paper_hand
from sshc.scenarios import paper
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
from sshc.synergy.linear import paper_synergy

__all__ = [
    "FAULT_CONTROLLERS",
    "STUDY_SETTINGS",
    "FaultConfig",
    "FaultRun",
    "finish_row",
    "record_run",
    "run_fault_rows",
    "run_faults",
    "summarise_study",
]

FAULT_CONTROLLERS = ("sshc", "filter_alone")
#: Plant-noise scenario ids shared with :mod:`sshc.scenarios.reproduce` (fig5 1, hold_noise 5).
_BASE_IDS = {"fig5": 1, "hold_noise": 5}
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


#: Safety settings of the study: the defaults, plus stuck-sensor detection (the paper's plant
#: has analogue noise, so a reading repeated bit for bit for 0.5 s means a stuck sensor).
STUDY_SETTINGS = FaultHandling(stuck_samples=25)


@dataclass(frozen=True)
class FaultConfig:
    """Settings of a fault study; the SSHC uses the project's defaults for ``noise_sd``."""

    seed: int = 0
    trials: int = 3
    noise_sd: float = float(np.sqrt(0.3))
    safe: FaultHandling = STUDY_SETTINGS
    controllers: tuple[str, ...] = FAULT_CONTROLLERS
    faults: tuple[str, ...] = tuple(f.name for f in FAULTS)

    def __post_init__(self) -> None:
        if self.trials < 1:
            raise ValueError(f"trials: must be >= 1, got {self.trials}")
        if not np.isfinite(self.noise_sd) or self.noise_sd <= 0:
            raise ValueError(f"noise_sd: must be a finite number > 0, got {self.noise_sd!r}")
        unknown = set(self.controllers) - set(FAULT_CONTROLLERS)
        if unknown:
            raise ValueError(f"controllers: unknown {sorted(unknown)}; choose from {FAULT_CONTROLLERS}")
        names = {f.name for f in FAULTS}
        if set(self.faults) - names:
            raise ValueError(
                f"faults: unknown {sorted(set(self.faults) - names)}; choose from {sorted(names)}"
            )


@dataclass(frozen=True)
class FaultRun:
    """The first trial's fig5 runs of the safe SSHC (clean and faulty), for the figures."""

    spec: FaultSpec
    clean: Trajectory
    faulty: Trajectory


def _controller(name: str, g: SynergyMap, config: FaultConfig) -> Controller:
    params = default_params(g, feedback_variance=config.noise_sd**2)
    return SSHController(params, features=feature_set(faults=config.safe) if name == "sshc" else ())


def _core(base: str, traj: Trajectory, g: SynergyMap) -> dict[str, float]:
    return paper.fig5_metrics(traj) if base == "fig5" else paper.hold_noise_metrics(traj, g)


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


def record_run(
    row: dict[str, float],
    checks: dict[str, float],
    counts: dict[str, float],
    controller: Controller,
    traj: Trajectory | None,
    core_clean: dict[str, float],
    core_of: Callable[[Trajectory], dict[str, float]],
    g: SynergyMap,
) -> bool:
    """Add one faulty run's metrics, their clean values and changes to ``row``, its output checks to
    ``checks`` and the safe controller's fault counts to ``counts``; False if the run crashed
    (``traj`` is None), in which case its metrics and their clean values are NaN: the means over
    trials then compare the faulty and the clean runs on the same trials (``compared`` of them)."""
    if traj is None:
        row["crashed"] = 1.0
        row["compared"] = 0.0
        row |= dict.fromkeys(core_clean, float("nan")) | {f"{k}_clean": float("nan") for k in core_clean}
        row |= {f"{k}_change": float("nan") for k in core_clean}
        return False
    row.setdefault("compared", 1.0)
    core = core_of(traj)
    row |= core | {f"{k}_clean": core_clean[k] for k in core}
    row |= {f"{k}_change": core[k] - core_clean[k] for k in core}
    for key, value in _output_checks(traj, g).items():
        checks[key] += value
    report = getattr(controller, "summary", None)
    summary: dict[str, float] = report() if callable(report) else {}
    for key in SUMMARY_COUNTS:
        counts[key] += summary.get(key, 0.0)
    return True


def finish_row(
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
    spec: FaultSpec, name: str, config: FaultConfig, trial: int, clean: dict[str, Trajectory]
) -> tuple[dict[str, float], Trajectory | None]:
    g = paper_synergy()
    g_ctl: SynergyMap = NaNRegionSynergy(g, spec.fault) if isinstance(spec.fault, NaNRegion) else g
    controller = _controller(name, g_ctl, config)
    row: dict[str, float] = {"crashed": 0.0, "injected": 0.0}
    checks = {"nonfinite_outputs": 0.0, "limit_violations": 0.0}
    counts = dict.fromkeys(SUMMARY_COUNTS, 0.0)
    fig5_traj = None
    for base, scenario in (("fig5", paper.fig5()), ("hold_noise", paper.hold_noise())):
        plant_seed = trial_seeds(config.seed, _BASE_IDS[base], config.trials)[trial]
        fault_seed = [config.seed, 100 + spec.fault_id, _BASE_IDS[base], trial]
        scen, plant, injected = _faulty_inputs(
            spec, scenario, paper_hand(noise_sd=config.noise_sd), fault_seed
        )
        traj = _run(controller, plant, scen, plant_seed)
        injected += getattr(plant, "injected", 0)
        row["injected"] += injected
        core_of = partial(_core, base, g=g)
        if (
            not record_run(row, checks, counts, controller, traj, core_of(clean[base]), core_of, g)
            or traj is None
        ):
            continue
        if base == "fig5":
            fig5_traj = traj
            if isinstance(spec.fault, CommandStop):
                row["motion_after_command_loss"] = motion_after_loss(
                    traj, g, spec.fault, config.safe.watchdog_s
                )
    return finish_row(row, checks, counts, name, spec.fault), fig5_traj


Rows = dict[str, dict[str, list[dict[str, float]]]]


def summarise_study(rows: list[dict[str, float]]) -> dict[str, float]:
    """:func:`~sshc.scenarios.trials.summarise` of a controller's trials, with ``compared`` the
    number of trials (those that did not crash) that both the faulty and the clean means are over."""
    out = summarise(rows)
    out["compared"] = float(sum(r.get("compared", 0.0) for r in rows))
    out.pop("compared_sd", None)
    out.pop("compared_missing", None)
    return out


def run_fault_rows(config: FaultConfig, progress: ProgressFn | None = None) -> tuple[Rows, list[FaultRun]]:
    """``{FAULT: {CONTROLLER: [per-trial metrics]}}`` and the first trial's fig5 runs of the
    safe SSHC for each fault; ``progress(done, total, label)`` after each controller's trial."""
    tick = ticker(progress, len(config.controllers) * config.trials)
    g = paper_synergy()
    specs = [f for f in FAULTS if f.name in config.faults]
    rows: Rows = {s.name: {c: [] for c in config.controllers} for s in specs}
    runs: list[FaultRun] = []
    for name in config.controllers:
        for trial in range(config.trials):
            clean: dict[str, Trajectory] = {}
            for base, scenario in (("fig5", paper.fig5()), ("hold_noise", paper.hold_noise())):
                seed = trial_seeds(config.seed, _BASE_IDS[base], config.trials)[trial]
                plant = paper_hand(noise_sd=config.noise_sd)
                clean[base] = simulate(
                    _controller(name, g, config), plant, scenario, np.random.default_rng(seed)
                )
            for spec in specs:
                row, fig5_traj = _fault_row(spec, name, config, trial, clean)
                rows[spec.name][name].append(row)
                if name == "sshc" and trial == 0 and fig5_traj is not None:
                    runs.append(FaultRun(spec, clean["fig5"], fig5_traj))
            tick(f"{name} trial {trial + 1}")
    return rows, runs


def run_faults(
    config: FaultConfig, progress: ProgressFn | None = None
) -> tuple[dict[str, dict[str, dict[str, float]]], list[FaultRun]]:
    """``{FAULT: {CONTROLLER: {METRIC: value}}}`` (mean and ``_sd`` over trials), and the runs of
    :func:`run_fault_rows` (``progress`` as there)."""
    rows, runs = run_fault_rows(config, progress)
    return {fault: {c: summarise_study(r) for c, r in per.items()} for fault, per in rows.items()}, runs
