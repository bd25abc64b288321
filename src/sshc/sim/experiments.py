"""The physics-simulated study: every grasp scenario for the SSHC and both baselines.

:func:`run_all` runs the scenarios of :mod:`sshc.sim.scenarios` on a hand of
:mod:`sshc.sim.setups` for each controller of :data:`CONTROLLERS` and returns the project's JSON
shape ``{"config": {...}, "scenarios": {SCENARIO: {CONTROLLER: {METRIC: value}}}}`` (the metrics of
:mod:`sshc.sim.metrics`).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from sshc._progress import ProgressFn, ticker
from sshc.scenarios.study import metrics_table
from sshc.sim.metrics import scenario_metrics
from sshc.sim.runs import CONTROLLERS, GraspRun, run_scenario
from sshc.sim.scenarios import SCENARIOS, SimScenario, build_scenario
from sshc.sim.setups import HandSetup, SimConfig

__all__ = ["benchmark_real_time_factor", "run_all", "run_one"]


def run_one(
    hand: HandSetup, name: str, controller: str, config: SimConfig
) -> tuple[GraspRun, dict[str, float], SimScenario]:
    """Build and run one scenario for one controller; (run, metrics, scenario)."""
    scenario = build_scenario(name, hand, config)
    run = run_scenario(hand, scenario, controller, config)
    reference = None
    if name in ("push_along", "push_off"):
        reference = run_scenario(hand, scenario, controller, config, apply_events=False)
    return run, scenario_metrics(run, hand, scenario, reference), scenario


def run_all(
    hand: HandSetup,
    config: SimConfig,
    scenarios: Sequence[str] = SCENARIOS,
    controllers: Sequence[str] = CONTROLLERS,
    keep_runs: bool = False,
    progress: ProgressFn | None = None,
) -> tuple[dict[str, Any], dict[tuple[str, str], GraspRun]]:
    """Every scenario for every controller: (JSON-shaped metrics, runs by (scenario, controller));
    ``progress(done, total, label)`` after each run (none by default)."""
    tick = ticker(progress, len(scenarios) * len(controllers))
    per_controller: dict[str, dict[str, dict[str, float]]] = {ctrl: {} for ctrl in controllers}
    runs: dict[tuple[str, str], GraspRun] = {}
    for name in scenarios:
        for ctrl in controllers:
            run, per_controller[ctrl][name], _ = run_one(hand, name, ctrl, config)
            if keep_runs:
                runs[(name, ctrl)] = run
            tick(f"{name}/{ctrl}")
    out = metrics_table(per_controller)
    header = {"hand": hand.name, **config.as_dict(), **dict(hand.info)}
    return {"config": header, "scenarios": out}, runs


def benchmark_real_time_factor(
    hand: HandSetup, config: SimConfig | None = None, scenario: str = "pinch_full", repeats: int = 2
) -> dict[str, float]:
    """Simulated seconds per wall-clock second of ``scenario`` on ``hand``, closed loop, per controller.

    Also ``"plant"``: the same commands replayed open loop through the plant alone. Prints one line
    per entry and returns the best of ``repeats`` runs each. Timing only; nothing asserts on it.
    """
    import time

    cfg = SimConfig() if config is None else config
    sc = build_scenario(scenario, hand, cfg)
    out: dict[str, float] = {}
    plant = hand.make_plant(sc.objects, noise_sd=cfg.noise_sd, feedback_delay=cfg.feedback_delay, dt=cfg.dt)
    for name in CONTROLLERS:
        best = np.inf
        for _ in range(repeats):
            start = time.perf_counter()
            run = run_scenario(hand, sc, name, cfg, plant=plant)
            best = min(best, time.perf_counter() - start)
        out[name] = float(run.time[-1] / best)
    commands = run.joint_command
    best = np.inf
    for _ in range(repeats):
        plant.reset(seed=cfg.seed, posture=commands[0])
        start = time.perf_counter()
        for q in commands:
            plant.step(q)
            plant.contact_forces()
        best = min(best, time.perf_counter() - start)
    out["plant"] = float(commands.shape[0] * cfg.dt / best)
    for name, factor in out.items():
        print(f"{hand.name} hand, {scenario}, {name}: {factor:.1f} x real time")
    return out
