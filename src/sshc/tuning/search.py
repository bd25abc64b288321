"""Tuning a controller for an objective over the sweep machinery: a Sobol design, one refinement
around the best point, the Pareto front, and a check on held-out seeds.

:func:`tune` runs (through ``run``, a sweep driver) a scrambled Sobol design of the tuning axes
on the tuning seeds, with the default controller as one point; then a second Sobol design in the
box shrunk :data:`REFINE_SHRINK` times around the best point that meets the constraints. The
chosen point is the feasible one of lowest objective; :func:`heldout` compares it with the
default on seeds neither was chosen on.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from typing import Any, NamedTuple

from sshc.config import ControllerConfig
from sshc.tuning.cells import Cell, make_cells, point_key
from sshc.tuning.measures import Constraint, Measure, Objective, feasible, measure_values, score
from sshc.tuning.pareto import pareto_front
from sshc.tuning.scenarios import default_config
from sshc.tuning.settings import apply_settings
from sshc.tuning.spec import Axis, Point, SweepSpec, design_points
from sshc.tuning.store import ResultStore

__all__ = [
    "DEFAULT_AXES",
    "REFINE_SHRINK",
    "Candidate",
    "HeldOut",
    "TuneProblem",
    "TuneResult",
    "heldout",
    "tune",
]

#: The axes tuned when none are given, per hand.
DEFAULT_AXES: dict[str, tuple[Axis, ...]] = {
    hand: (
        Axis("filter.q_p_scale", low=lo, high=hi, log=True),
        Axis("filter.q_v", low=1e-3, high=1.0, log=True),
        Axis("filter.r_c", low=1e-3, high=1.0, log=True),
        Axis("rest_hold.threshold", low=8.0, high=16.0),
        Axis("stall_restart.restart_quantile", low=0.1, high=0.9),
    )
    for hand, (lo, hi) in {"paper": (1e-5, 1e-2), "mpl": (3e-5, 3e-3)}.items()
}
#: How many times narrower the refinement's box is than the first design's, on every axis.
REFINE_SHRINK = 4.0

#: ``run(cells)``: run the cells not yet done (a sweep driver bound to a store).
Runner = Callable[[Sequence[Cell]], Any]


@dataclass(frozen=True)
class TuneProblem:
    """What to tune: the hand, the objective and constraints, the axes, the budget and the seeds."""

    hand: str
    objective: Objective
    constraints: tuple[Constraint, ...] = ()
    axes: tuple[Axis, ...] = ()
    samples: int = 32
    refine: int = 16
    seeds: tuple[int, ...] = tuple(range(10))
    design_seed: int = 0
    noise_sd: float = math.nan
    base: ControllerConfig | None = None

    @property
    def measures(self) -> tuple[Measure, ...]:
        """The objective's measures, then the constraints' others."""
        out = list(self.objective.measures)
        out += [c.measure for c in self.constraints if c.measure.name not in {m.name for m in out}]
        return tuple(out)

    def spec(self, axes: tuple[Axis, ...], samples: int, seed: int, seeds: tuple[int, ...]) -> SweepSpec:
        return SweepSpec(
            hand=self.hand,
            scenarios=tuple(dict.fromkeys(m.scenario for m in self.measures)),
            seeds=seeds,
            axes=axes,
            design="sobol",
            samples=samples,
            design_seed=seed,
            noise_sd=self.noise_sd,
            base=self.base or default_config(self.hand),
        )


class Candidate(NamedTuple):
    """A settings point: its key, the axes' values, its configuration, measures and score."""

    point: str
    settings: Point
    config: ControllerConfig
    values: dict[str, float]
    score: float
    feasible: bool


class TuneResult(NamedTuple):
    """Every point evaluated (the default first), the feasible Pareto front, the chosen point."""

    candidates: list[Candidate]
    front: list[int]
    chosen: int | None
    default: int
    cells: int


def _refined_axes(axes: tuple[Axis, ...], best: Point) -> tuple[Axis, ...]:
    values = dict(best)
    out = []
    for a in axes:
        if a.values:
            out.append(a)
            continue
        v = float(values[a.name])
        if a.log:
            half = math.log(a.high / a.low) / (2 * REFINE_SHRINK)
            lo, hi = max(a.low, v * math.exp(-half)), min(a.high, v * math.exp(half))
        else:
            half = (a.high - a.low) / (2 * REFINE_SHRINK)
            lo, hi = max(a.low, v - half), min(a.high, v + half)
        out.append(replace(a, low=lo, high=hi) if hi > lo else a)
    return tuple(out)


def _evaluate(
    problem: TuneProblem, spec: SweepSpec, points: list[Point], store: ResultStore, run: Runner
) -> tuple[dict[str, tuple[Point, ControllerConfig]], dict[str, dict[str, float]], int]:
    cells = make_cells(spec, points)
    run(cells)
    values = measure_values(store.read(cells), problem.measures)
    info = {}
    for p in points:
        config = apply_settings(spec.base, p)
        info[point_key(spec.hand, spec.noise, config)] = (p, config)
    return info, values, len(cells)


def tune(problem: TuneProblem, store: ResultStore, run: Runner) -> TuneResult:
    """Search the settings of ``problem`` on its tuning seeds (see the module notes).

    ``run(cells)`` runs the cells not yet in ``store`` (e.g. :func:`~sshc.tuning.drivers.run_sweep`
    bound to the store and a driver); cells already there are reused, so a rerun resumes.
    """
    axes = problem.axes or DEFAULT_AXES[problem.hand]
    first = problem.spec(axes, problem.samples, problem.design_seed, problem.seeds)
    info, values, n_cells = _evaluate(problem, first, design_points(first), store, run)
    default_key = next(iter(info))  # include_base: the base configuration is the first point

    def candidates() -> list[Candidate]:
        ref = values[default_key]
        out = []
        for key, (p, config) in info.items():
            v = values[key]
            out.append(
                Candidate(
                    key, p, config, v, score(v, ref, problem.objective), feasible(v, problem.constraints)
                )
            )
        return out

    cands = candidates()
    if problem.refine > 0:
        pool = [c for c in cands if c.feasible] or cands
        best = min(pool, key=lambda c: c.score)
        second = replace(
            problem.spec(
                _refined_axes(axes, best.settings), problem.refine, problem.design_seed + 1, problem.seeds
            ),
            include_base=False,
        )
        more_info, more_values, more_cells = _evaluate(problem, second, design_points(second), store, run)
        for key in more_info:
            info.setdefault(key, more_info[key])
        values |= more_values
        n_cells += more_cells
        cands = candidates()
    ok = [i for i, c in enumerate(cands) if c.feasible]
    front = (
        [
            ok[i]
            for i in pareto_front(
                [[c.values[m.name] for m in problem.objective.measures] for c in (cands[j] for j in ok)],
                [m.higher_is_better for m in problem.objective.measures],
            )
        ]
        if ok
        else []
    )
    chosen = min(ok, key=lambda i: cands[i].score) if ok else None
    return TuneResult(cands, front, chosen, 0, n_cells)


class HeldOut(NamedTuple):
    """The default and the tuned controller measured on held-out seeds."""

    seeds: tuple[int, ...]
    default: dict[str, float]
    tuned: dict[str, float]
    default_score: float
    tuned_score: float
    default_feasible: bool
    tuned_feasible: bool


def heldout(
    problem: TuneProblem, tuned: ControllerConfig, seeds: tuple[int, ...], store: ResultStore, run: Runner
) -> HeldOut:
    """The problem's measures for the default and ``tuned`` on ``seeds`` (scores relative to the
    default on those seeds)."""
    spec = problem.spec(problem.axes or DEFAULT_AXES[problem.hand], 1, 0, seeds)
    base = spec.base
    by_key: dict[str, Cell] = {}
    keys = []
    for config in (base, tuned):
        for cell in make_cells(replace(spec, base=config, include_base=False), [()]):
            by_key.setdefault(cell.key, cell)
        keys.append(point_key(spec.hand, spec.noise, config))
    cells = list(by_key.values())
    run(cells)
    values = measure_values(store.read(cells), problem.measures)
    d, t = values[keys[0]], values[keys[1]]
    return HeldOut(
        seeds,
        d,
        t,
        score(d, d, problem.objective),
        score(t, d, problem.objective),
        feasible(d, problem.constraints),
        feasible(t, problem.constraints),
    )
