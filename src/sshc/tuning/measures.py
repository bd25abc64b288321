"""Measures of a settings point over its trials, and the objective and constraints of a tuning.

A **measure** is ``SCENARIO.METRIC:STAT``: a per-trial metric of a scenario summarised over the
point's trials by ``mean``, ``median``, ``p95`` (the smallest trial value that at least 95 % of
the trials do not exceed: with 20 trials the second worst, with 10 or fewer the worst) or
``worst`` (the largest; the smallest for a metric where larger is better). A trial whose event
never happened (NaN) counts as the worst possible value (``inf``). Short names
(:data:`ALIASES`, which take a statistic too: ``drift:p95``): ``release_p95`` =
``release.latency_s:p95`` (per trial the worst release latency over the four hold times),
``drift`` = ``hold_noise.drift_rms:mean``, ``jitter``, ``compliance`` =
``along.retained_fraction:mean`` (larger is better), ``off_residual``, ``velocity_error`` =
``free.velocity_error:mean`` (the paper's hand), ``mismatch``.

An **objective** ``"release_p95=1,drift=0.5"`` is the weighted sum of its measures, each divided
by the reference point's value (the default controller's), with the sign that makes smaller
better: the reference scores the sum of the weights, and a lower score is better. A
**constraint** ``"release_p95<=0.25"`` bounds a measure in its own units (``<=``, ``<``, ``>=``,
``>``).
"""

from __future__ import annotations

import math
import re
from collections.abc import Iterable, Mapping, Sequence
from typing import Any, NamedTuple

import numpy as np

from sshc.tuning.scenarios import HIGHER_IS_BETTER, SCENARIOS

__all__ = [
    "ALIASES",
    "STATS",
    "Constraint",
    "Measure",
    "Objective",
    "feasible",
    "measure_values",
    "parse_constraint",
    "parse_measure",
    "parse_objective",
    "score",
]

STATS = ("mean", "median", "p95", "worst")
_COMMON = {
    "release_p95": "release.latency_s:p95",
    "release_worst": "release.latency_s:worst",
    "release": "release.latency_s:mean",
    "drift": "hold_noise.drift_rms:mean",
    "jitter": "hold_noise.jitter_rms:mean",
    "compliance": "along.retained_fraction:mean",
    "off_residual": "off.residual_fraction:mean",
}
#: Short measure names per hand.
ALIASES: dict[str, dict[str, str]] = {
    "paper": {**_COMMON, "velocity_error": "free.velocity_error:mean", "mismatch": "fig5.hold_mismatch:mean"},
    "mpl": {**_COMMON, "mismatch": "grasp.hold_mismatch:mean"},
}


class Measure(NamedTuple):
    """``scenario.metric:stat``, under the ``name`` it was given."""

    name: str
    scenario: str
    metric: str
    stat: str

    @property
    def higher_is_better(self) -> bool:
        return self.metric in HIGHER_IS_BETTER


def parse_measure(text: str, hand: str) -> Measure:
    """A measure from its short name or ``SCENARIO.METRIC[:STAT]`` (``mean`` by default)."""
    name = text.strip()
    short, colon, given = name.partition(":")
    aliases = ALIASES.get(hand, {})
    head, _, stat = aliases.get(short, short).partition(":")
    if colon:  # drift:p95, or SCENARIO.METRIC:STAT
        stat = given
    scenario, dot, metric = head.partition(".")
    stat = stat or "mean"
    if not dot or not metric:
        known = ", ".join(ALIASES.get(hand, {}))
        raise ValueError(f"measure {name!r}: expected SCENARIO.METRIC[:STAT] or one of {known}")
    if scenario not in SCENARIOS.get(hand, {}):
        raise ValueError(f"measure {name!r}: the {hand} hand has no scenario {scenario!r}")
    if stat not in STATS:
        raise ValueError(f"measure {name!r}: unknown statistic {stat!r}; known: {', '.join(STATS)}")
    return Measure(name, scenario, metric, stat)


def _summary(values: Sequence[float], measure: Measure) -> float:
    v = np.asarray(values, dtype=np.float64)
    v = np.where(np.isnan(v), -np.inf if measure.higher_is_better else np.inf, v)
    if measure.stat == "mean":
        with np.errstate(invalid="ignore"):
            return float(np.mean(v))
    if measure.stat == "median":
        return float(np.quantile(v, 0.5, method="inverted_cdf"))
    if measure.stat == "p95":
        return float(np.quantile(v, 0.95, method="inverted_cdf"))
    return float(np.min(v) if measure.higher_is_better else np.max(v))


def measure_values(table: Any, measures: Iterable[Measure]) -> dict[str, dict[str, float]]:
    """``{point: {measure name: value}}`` from a sweep's rows (a ``pyarrow.Table`` or a mapping of
    columns ``point``, ``scenario``, ``metric``, ``value``), over every seed of each point.

    Raises
    ------
    ValueError
        A metric the scenario does not report.
    """
    columns = table.to_pydict() if hasattr(table, "to_pydict") else table
    groups: dict[tuple[str, str, str], list[float]] = {}
    for point, scenario, metric, value in zip(
        columns["point"], columns["scenario"], columns["metric"], columns["value"], strict=True
    ):
        groups.setdefault((point, scenario, metric), []).append(value)
    points = list(dict.fromkeys(columns["point"]))
    reported = {(s, m) for _, s, m in groups}
    out: dict[str, dict[str, float]] = {p: {} for p in points}
    for measure in measures:
        if (measure.scenario, measure.metric) not in reported:
            metrics = sorted(m for s, m in reported if s == measure.scenario)
            raise ValueError(
                f"measure {measure.name!r}: {measure.scenario} has no {measure.metric!r}; it has {metrics}"
            )
        for p in points:
            values = groups.get((p, measure.scenario, measure.metric))
            out[p][measure.name] = math.nan if values is None else _summary(values, measure)
    return out


class Objective(NamedTuple):
    """Weighted measures: ``((measure, weight), ...)``."""

    terms: tuple[tuple[Measure, float], ...]

    @property
    def measures(self) -> tuple[Measure, ...]:
        return tuple(m for m, _ in self.terms)


def parse_objective(text: str, hand: str) -> Objective:
    """``"NAME=W,NAME=W,..."`` (weights > 0; ``NAME`` alone weighs 1)."""
    terms = []
    for part in text.split(","):
        if not part.strip():
            raise ValueError(f"objective {text!r}: an empty term")
        name, eq, weight = part.partition("=")
        try:
            w = float(weight) if eq else 1.0
        except ValueError:
            raise ValueError(f"objective {text!r}: weight of {name.strip()!r} is not a number") from None
        if not (math.isfinite(w) and w > 0):
            raise ValueError(f"objective {text!r}: weight of {name.strip()!r} must be > 0")
        terms.append((parse_measure(name, hand), w))
    if len({m.name for m, _ in terms}) != len(terms):
        raise ValueError(f"objective {text!r}: a measure is named twice")
    return Objective(tuple(terms))


class Constraint(NamedTuple):
    """``measure op bound``."""

    measure: Measure
    op: str
    bound: float

    def holds(self, value: float) -> bool:
        ops = {
            "<=": value <= self.bound,
            "<": value < self.bound,
            ">=": value >= self.bound,
            ">": value > self.bound,
        }
        return bool(ops[self.op])

    def __str__(self) -> str:
        return f"{self.measure.name}{self.op}{self.bound:g}"


_CONSTRAINT = re.compile(r"^\s*([^<>=\s]+)\s*(<=|>=|<|>)\s*([^<>=\s]+)\s*$")


def parse_constraint(text: str, hand: str) -> Constraint:
    """``"NAME<=X"`` (or ``<``, ``>=``, ``>``), ``X`` in the measure's units."""
    match = _CONSTRAINT.match(text)
    if match is None:
        raise ValueError(f"constraint {text!r}: expected MEASURE<=X (or <, >=, >), e.g. release_p95<=0.25")
    try:
        bound = float(match.group(3))
    except ValueError:
        raise ValueError(f"constraint {text!r}: {match.group(3)!r} is not a number") from None
    if not math.isfinite(bound):
        raise ValueError(f"constraint {text!r}: the bound must be finite")
    return Constraint(parse_measure(match.group(1), hand), match.group(2), bound)


def score(values: Mapping[str, float], reference: Mapping[str, float], objective: Objective) -> float:
    """The objective of a point: ``sum(w * sign * value / |reference value|)`` (``sign`` -1 where
    larger is better; a reference of 0 or not finite divides by 1). Lower is better; NaN or a
    worst-possible value gives ``inf``."""
    total = 0.0
    for measure, weight in objective.terms:
        v, ref = values[measure.name], reference[measure.name]
        scale = abs(ref) if math.isfinite(ref) and ref != 0 else 1.0
        term = (-v if measure.higher_is_better else v) * weight / scale
        if math.isnan(term) or term == math.inf:
            return math.inf
        total += term
    return total


def feasible(values: Mapping[str, float], constraints: Iterable[Constraint]) -> bool:
    """Whether every constraint holds (a NaN value fails)."""
    return all(c.holds(values[c.measure.name]) for c in constraints)
