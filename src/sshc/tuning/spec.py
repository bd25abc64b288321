"""A sweep specification (TOML): the hand, scenarios, seeds, the settings axes and their design.

::

    hand = "paper"                    # paper | mpl
    scenarios = ["release", "along", "hold_noise"]
    seeds = "0-9"                     # "A-B" (inclusive) or a list of whole numbers
    seeds_per_cell = 10               # one cell: one batched job over this many seeds (default: all)
    noise_sd = 0.5477                 # plant feedback noise sd (default: the hand's study's)
    base = "controller.toml"          # configuration the axes change (default: the hand's default)

    [design]
    kind = "sobol"                    # grid | random | sobol
    samples = 64                      # random, sobol: number of settings points
    seed = 0                          # random, sobol: the design's seed
    include_base = true               # random, sobol: the base configuration is a point too

    [axes]                            # each a setting of the controller configuration file
    "filter.q_p_scale" = { low = 1e-5, high = 1e-2, log = true }   # continuous (num = K: grid levels)
    "push_restart.enabled" = { values = [true, false] }             # discrete

    [pareto]                          # optional: the two measures of the Pareto figure
    measures = ["release_p95", "drift"]

:func:`read_sweep_spec` reads one (a one-line error naming the file and the key for anything
wrong); :func:`design_points` lays out its settings points.
"""

from __future__ import annotations

import itertools
import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from sshc.config import ControllerConfig, read_controller_config, read_toml
from sshc.tuning.scenarios import DEFAULT_NOISE_SD, SCENARIOS, default_config
from sshc.tuning.settings import apply_settings, check_axis_name, setting_default

__all__ = ["DESIGNS", "Axis", "SweepSpec", "design_points", "parse_seeds", "read_sweep_spec"]

DESIGNS = ("grid", "random", "sobol")
#: Significant digits a continuous axis's values keep (so that a written configuration reads well).
SIGNIFICANT = 4
_TOP = {"hand", "scenarios", "seeds", "seeds_per_cell", "noise_sd", "base", "design", "axes", "pareto"}

#: A settings point: ``((axis name, value), ...)`` in the spec's axis order.
Point = tuple[tuple[str, Any], ...]


@dataclass(frozen=True)
class Axis:
    """One setting swept: discrete ``values``, or a continuous range ``[low, high]`` (``log``:
    uniform in the logarithm; ``num``: the grid's number of levels)."""

    name: str
    values: tuple[Any, ...] = ()
    low: float = math.nan
    high: float = math.nan
    log: bool = False
    num: int = 0
    integer: bool = False

    def level(self, u: float) -> Any:
        """The value at ``u`` in [0, 1] of the axis (a discrete axis: its ``floor(u K)``-th value);
        a continuous value is rounded to :data:`SIGNIFICANT` digits (a whole number for an integer
        setting)."""
        if self.values:
            return self.values[min(int(u * len(self.values)), len(self.values) - 1)]
        value = self.low * (self.high / self.low) ** u if self.log else self.low + u * (self.high - self.low)
        return round(value) if self.integer else float(f"{value:.{SIGNIFICANT}g}")

    def levels(self) -> tuple[Any, ...]:
        """The grid's levels: the values, or ``num`` points from ``low`` to ``high`` inclusive."""
        if self.values:
            return self.values
        if self.num == 1:
            return (self.level(0.5),)
        return tuple(self.level(i / (self.num - 1)) for i in range(self.num))


@dataclass(frozen=True)
class SweepSpec:
    """What a spec file says (:func:`read_sweep_spec`); ``base`` is the configuration the axes change."""

    hand: str
    scenarios: tuple[str, ...]
    seeds: tuple[int, ...]
    axes: tuple[Axis, ...]
    design: str = "grid"
    samples: int = 0
    design_seed: int = 0
    include_base: bool = True
    seeds_per_cell: int = 0
    noise_sd: float = math.nan
    base: ControllerConfig = field(default_factory=ControllerConfig)
    pareto: tuple[str, ...] = ()

    @property
    def noise(self) -> float:
        """The plant's feedback noise sd: the spec's, else the hand's default."""
        return DEFAULT_NOISE_SD[self.hand] if math.isnan(self.noise_sd) else self.noise_sd

    def seed_chunks(self) -> list[tuple[int, ...]]:
        """The seeds split into the cells' batches, in order."""
        size = self.seeds_per_cell or len(self.seeds)
        return [self.seeds[i : i + size] for i in range(0, len(self.seeds), size)]


def parse_seeds(value: object, where: str = "seeds") -> tuple[int, ...]:
    """``"A-B"`` (inclusive), ``"A"``, or a list of distinct whole numbers >= 0."""
    if isinstance(value, str):
        first, sep, last = value.partition("-")
        try:
            a, b = int(first), int(last) if sep else int(first)
        except ValueError:
            raise ValueError(f"{where}: expected 'A-B' or a list of whole numbers, got {value!r}") from None
        if a < 0 or b < a:
            raise ValueError(f"{where}: expected 0 <= A <= B in 'A-B', got {value!r}")
        return tuple(range(a, b + 1))
    if (
        isinstance(value, list)
        and value
        and all(isinstance(v, int) and not isinstance(v, bool) for v in value)
    ):
        if min(value) < 0 or len(set(value)) != len(value):
            raise ValueError(f"{where}: seeds must be distinct whole numbers >= 0")
        return tuple(value)
    raise ValueError(f"{where}: expected 'A-B' or a non-empty list of whole numbers, got {value!r}")


def _whole(table: dict[str, Any], key: str, where: str, default: int, minimum: int) -> int:
    value = table.get(key, default)
    if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
        raise ValueError(f"{where}{key}: expected a whole number >= {minimum}, got {value!r}")
    return value


def _axis(name: str, table: object, base: ControllerConfig) -> Axis:
    where = f"axes.{name}"
    try:
        check_axis_name(name)
    except ValueError as exc:
        raise ValueError(f"axes: {exc}") from None
    if not isinstance(table, dict):
        raise ValueError(f"{where}: expected a table {{ values = [...] }} or {{ low = ..., high = ... }}")
    unknown = set(table) - {"values", "low", "high", "log", "num"}
    if unknown:
        raise ValueError(f"{where}.{sorted(unknown)[0]}: unknown key; known: log, low, high, num, values")
    if "values" in table:
        values = table["values"]
        if set(table) != {"values"} or not isinstance(values, list) or not values:
            raise ValueError(f"{where}.values: expected a non-empty list (and no low, high, log, num)")
        for v in values:  # each value must be one the setting takes
            try:
                apply_settings(base, [(name, v)])
            except ValueError as exc:
                raise ValueError(f"{where}.values: {exc}") from None
        return Axis(name, values=tuple(values))
    if "low" not in table or "high" not in table:
        raise ValueError(f"{where}: needs values = [...], or low and high")
    low, high, log = table["low"], table["high"], table.get("log", False)
    for key, v in (("low", low), ("high", high)):
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise ValueError(f"{where}.{key}: expected a number, got {v!r}")
    if not low < high:
        raise ValueError(f"{where}: needs low < high, got {low!r}, {high!r}")
    if not isinstance(log, bool) or (log and low <= 0):
        raise ValueError(f"{where}.log: expected true or false (true needs low > 0)")
    default = setting_default(name, base)
    if isinstance(default, (bool, str)):
        raise ValueError(f"{where}: {name} is not a number; give values = [...]")
    num = _whole(table, "num", f"{where}.", 0, 0)
    integer = isinstance(default, int) or (default is None)
    axis = Axis(name, low=float(low), high=float(high), log=log, num=num, integer=integer)
    for v in (axis.level(0.0), axis.level(1.0)):
        try:
            apply_settings(base, [(name, v)])
        except ValueError as exc:
            raise ValueError(f"{where}: {exc}") from None
    return axis


def _parse(data: dict[str, Any], folder: Path) -> SweepSpec:
    for key in data:
        if key not in _TOP:
            raise ValueError(f"{key}: unknown key; known: {sorted(_TOP)}")
    hand = data.get("hand", "paper")
    if hand not in SCENARIOS:
        raise ValueError(f"hand: unknown hand {hand!r}; known: {list(SCENARIOS)}")
    scenarios = data.get("scenarios")
    if not isinstance(scenarios, list) or not scenarios or not all(isinstance(s, str) for s in scenarios):
        raise ValueError(f"scenarios: expected a non-empty list of names from {list(SCENARIOS[hand])}")
    for s in scenarios:
        if s not in SCENARIOS[hand]:
            raise ValueError(
                f"scenarios: the {hand} hand has no scenario {s!r}; known: {list(SCENARIOS[hand])}"
            )
    if len(set(scenarios)) != len(scenarios):
        raise ValueError("scenarios: a scenario is named twice")
    if "seeds" not in data:
        raise ValueError('seeds: missing (e.g. seeds = "0-9")')
    seeds = parse_seeds(data["seeds"])
    per_cell = _whole(data, "seeds_per_cell", "", 0, 1) if "seeds_per_cell" in data else 0
    noise = data.get("noise_sd", math.nan)
    if "noise_sd" in data and (
        isinstance(noise, bool) or not isinstance(noise, (int, float)) or not noise > 0
    ):
        raise ValueError(f"noise_sd: expected a number > 0, got {noise!r}")
    base = default_config(hand)
    if "base" in data:
        if not isinstance(data["base"], str):
            raise ValueError("base: expected the path of a controller configuration file")
        path = Path(data["base"])
        base = read_controller_config(path if path.is_absolute() else folder / path)
    design = data.get("design", {})
    if not isinstance(design, dict):
        raise ValueError("design: expected a table")
    for key in design:
        if key not in {"kind", "samples", "seed", "include_base"}:
            raise ValueError(f"design.{key}: unknown key; known: include_base, kind, samples, seed")
    kind = design.get("kind", "grid")
    if kind not in DESIGNS:
        raise ValueError(f"design.kind: expected one of {DESIGNS}, got {kind!r}")
    samples = _whole(design, "samples", "design.", 0, 1 if kind != "grid" else 0)
    include = design.get("include_base", True)
    if not isinstance(include, bool):
        raise ValueError(f"design.include_base: expected true or false, got {include!r}")
    axes_table = data.get("axes")
    if not isinstance(axes_table, dict) or not axes_table:
        raise ValueError('axes: expected a table with at least one setting, e.g. "filter.q_p_scale" = {...}')
    axes = tuple(_axis(name, table, base) for name, table in axes_table.items())
    if kind == "grid":
        for axis in axes:
            if not axis.values and axis.num < 1:
                raise ValueError(f"axes.{axis.name}.num: a grid needs num >= 1 levels of a range")
    pareto = data.get("pareto", {})
    measures: tuple[str, ...] = ()
    if pareto:
        from sshc.tuning.measures import parse_measure

        if not isinstance(pareto, dict) or set(pareto) != {"measures"}:
            raise ValueError("pareto: expected a table with measures = [X, Y]")
        names = pareto["measures"]
        if not isinstance(names, list) or len(names) != 2 or not all(isinstance(n, str) for n in names):
            raise ValueError('pareto.measures: expected two measure names, e.g. ["release_p95", "drift"]')
        for n in names:
            m = parse_measure(n, hand)
            if m.scenario not in scenarios:
                raise ValueError(
                    f"pareto.measures: {n!r} needs scenario {m.scenario!r}, which the sweep does not run"
                )
        measures = tuple(names)
    return SweepSpec(
        hand=hand,
        scenarios=tuple(scenarios),
        seeds=seeds,
        axes=axes,
        design=kind,
        samples=samples,
        design_seed=_whole(design, "seed", "design.", 0, 0),
        include_base=include and kind != "grid",
        seeds_per_cell=per_cell,
        noise_sd=float(noise),
        base=base,
        pareto=measures,
    )


def read_sweep_spec(path: str | os.PathLike[str]) -> SweepSpec:
    """Read a sweep spec (TOML); ``base`` is relative to the spec's folder.

    Raises
    ------
    ValueError
        One line naming the file and the key for anything unreadable, unknown or invalid.
    """
    where = os.fspath(path)
    data = read_toml(path)
    try:
        return _parse(data, Path(path).parent)
    except ValueError as exc:
        raise ValueError(f"{where}: {exc}") from None


def _unit_points(spec: SweepSpec) -> np.ndarray:
    d = len(spec.axes)
    if spec.design == "random":
        return np.random.default_rng(spec.design_seed).random((spec.samples, d))
    from scipy.stats import qmc

    sobol = qmc.Sobol(d, scramble=True, seed=np.random.default_rng(spec.design_seed))
    return np.asarray(sobol.random_base2(max(0, math.ceil(math.log2(spec.samples)))))[: spec.samples]


def design_points(spec: SweepSpec) -> list[Point]:
    """The settings points of the design, in order, without repeats: the grid's product (the last
    axis fastest), or ``samples`` random or Sobol points (the base configuration first when
    ``include_base``, as the axes' values of ``base``)."""
    names = [a.name for a in spec.axes]
    if spec.design == "grid":
        raw: list[Point] = [
            tuple(zip(names, combo, strict=True))
            for combo in itertools.product(*(a.levels() for a in spec.axes))
        ]
    else:
        raw = [
            tuple((a.name, a.level(float(u))) for a, u in zip(spec.axes, row, strict=True))
            for row in _unit_points(spec)
        ]
        if spec.include_base:
            raw.insert(0, tuple((n, setting_default(n, spec.base)) for n in names))
    seen: set[Point] = set()
    out = []
    for p in raw:
        if p not in seen:
            seen.add(p)
            out.append(p)
    return out
