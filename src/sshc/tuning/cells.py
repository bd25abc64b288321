"""Sweep cells: one settings point x scenario x batch of seeds, content-addressed, and its runner.

A cell's key hashes everything its result depends on: the hand, the scenario, the seeds, the
plant's noise, the whole controller configuration (canonical JSON) and the package version. Two
sweeps that share a cell share its result; a change of version is a new cell. :func:`run_cell` is
a pure function of the cell: the same cell gives the same metrics, bit for bit, on any worker.
"""

from __future__ import annotations

import hashlib
import json
import time
from dataclasses import dataclass
from typing import Any, NamedTuple

from sshc.config import ControllerConfig
from sshc.tuning.scenarios import Columns, run_scenario
from sshc.tuning.settings import apply_settings, canonical_settings
from sshc.tuning.spec import Point, SweepSpec, design_points

__all__ = ["Cell", "CellResult", "make_cell", "make_cells", "point_key", "run_cell"]


def _version() -> str:
    from sshc import __version__

    return __version__


def _hash(payload: dict[str, Any], length: int) -> str:
    text = json.dumps(payload, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode("utf-8")).hexdigest()[:length]


@dataclass(frozen=True)
class Cell:
    """One batched job: ``scenario`` on ``hand`` for the controller ``config`` over ``seeds``.

    ``point`` identifies the settings point (hand, noise, configuration); ``settings`` are the
    swept axes' values (the table's settings columns); ``key`` is the content address.
    """

    key: str
    point: str
    hand: str
    scenario: str
    seeds: tuple[int, ...]
    noise_sd: float
    config: ControllerConfig
    settings: tuple[tuple[str, Any], ...]
    version: str


class CellResult(NamedTuple):
    """What a worker sends back: the per-trial metrics, the compute time (s), the worker's version."""

    key: str
    metrics: Columns
    seconds: float
    version: str


def point_key(hand: str, noise_sd: float, config: ControllerConfig) -> str:
    """The content address of a settings point (12 hex digits)."""
    return _hash({"hand": hand, "noise_sd": repr(float(noise_sd)), "config": canonical_settings(config)}, 12)


def make_cell(
    hand: str,
    scenario: str,
    seeds: tuple[int, ...],
    noise_sd: float,
    config: ControllerConfig,
    settings: Point = (),
) -> Cell:
    """The cell of these inputs, with its key (20 hex digits)."""
    version = _version()
    payload = {
        "hand": hand,
        "scenario": scenario,
        "seeds": list(seeds),
        "noise_sd": repr(float(noise_sd)),
        "config": canonical_settings(config),
        "version": version,
    }
    return Cell(
        _hash(payload, 20),
        point_key(hand, noise_sd, config),
        hand,
        scenario,
        tuple(seeds),
        float(noise_sd),
        config,
        tuple(settings),
        version,
    )


def make_cells(spec: SweepSpec, points: list[Point] | None = None) -> list[Cell]:
    """Every cell of ``spec`` (its design's points unless ``points`` is given): points x scenarios x
    seed batches, in that nesting order, without repeats."""
    cells: dict[str, Cell] = {}
    for point in design_points(spec) if points is None else points:
        config = apply_settings(spec.base, point)
        for scenario in spec.scenarios:
            for chunk in spec.seed_chunks():
                cell = make_cell(spec.hand, scenario, chunk, spec.noise, config, point)
                cells.setdefault(cell.key, cell)
    return list(cells.values())


def run_cell(cell: Cell) -> CellResult:
    """Run a cell: its scenario for its controller over its seeds, as one batch.

    Raises
    ------
    RuntimeError
        The package version here is not the cell's (a worker with another sshc installed).
    """
    version = _version()
    if version != cell.version:
        raise RuntimeError(f"cell {cell.key}: made by sshc {cell.version}, run by sshc {version}")
    start = time.perf_counter()
    metrics = run_scenario(cell.hand, cell.scenario, cell.config, cell.seeds, cell.noise_sd)
    return CellResult(cell.key, metrics, time.perf_counter() - start, version)
