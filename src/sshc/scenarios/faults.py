"""Fault injection: corrupted feedback, corrupted command streams and a partly undefined G.

Each fault is an immutable description; randomness comes only from the ``numpy.random.Generator``
passed in, so the same seed injects the same faults bit for bit. Three kinds:

* feedback faults corrupt what the controller reads (:class:`FaultyPlant` wraps any scenario
  plant; the true joint positions are untouched);
* command faults rewrite the scenario's command stream (:func:`inject_commands`);
* :class:`NaNRegionSynergy` wraps a synergy map so that it returns NaN on part of its domain.

Times are seconds from the start of the scenario. :data:`FAULTS` lists the fault scenarios of the
paper's hand, each with its family (one figure per family).
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike

from sshc._validate import FloatArray
from sshc.scenarios.simulate import Scenario, ScenarioPlant
from sshc.synergy.base import Box, SynergyMap

__all__ = [
    "FAULTS",
    "Blackout",
    "CommandGlitches",
    "CommandStop",
    "DeadJoint",
    "Dropouts",
    "FaultSpec",
    "FaultyPlant",
    "FeedbackFault",
    "NaNRegion",
    "NaNRegionSynergy",
    "Spikes",
    "StuckSensor",
    "inject_commands",
]


def _during(k: int, dt: float, start: float, duration: float) -> bool:
    t = k * dt
    return start - 1e-9 <= t < start + duration - 1e-9


@dataclass(frozen=True)
class Dropouts:
    """Each joint's reading is missing (NaN) with probability ``rate``, independently per sample."""

    rate: float = 0.3

    def corrupt(self, k: int, dt: float, feedback: FloatArray, rng: np.random.Generator) -> FloatArray:
        return np.where(rng.random(feedback.shape[0]) < self.rate, np.nan, feedback)


@dataclass(frozen=True)
class Blackout:
    """Every reading missing from ``start`` for ``duration`` seconds."""

    start: float = 1.0
    duration: float = 0.2

    def corrupt(self, k: int, dt: float, feedback: FloatArray, rng: np.random.Generator) -> FloatArray:
        return np.full_like(feedback, np.nan) if _during(k, dt, self.start, self.duration) else feedback


@dataclass(frozen=True)
class DeadJoint:
    """``joint``'s sensor gives nothing (NaN) from ``start`` for ``duration`` seconds."""

    joint: int = 1
    start: float = 1.5
    duration: float = 2.0

    def corrupt(self, k: int, dt: float, feedback: FloatArray, rng: np.random.Generator) -> FloatArray:
        if not _during(k, dt, self.start, self.duration):
            return feedback
        out = feedback.copy()
        out[self.joint] = np.nan
        return out


@dataclass(frozen=True)
class Spikes:
    """With probability ``rate`` per sample, one random joint reads ``size`` too high."""

    rate: float = 0.01
    size: float = 5.0

    def corrupt(self, k: int, dt: float, feedback: FloatArray, rng: np.random.Generator) -> FloatArray:
        hit, joint = rng.random() < self.rate, rng.integers(feedback.shape[0])
        if not hit:
            return feedback
        out = feedback.copy()
        out[joint] += self.size
        return out


@dataclass(frozen=True)
class StuckSensor:
    """From ``start`` on, ``joint`` keeps reporting the value it read at ``start``."""

    joint: int = 0
    start: float = 1.0


FeedbackFault = Dropouts | Blackout | DeadJoint | Spikes | StuckSensor


@dataclass(frozen=True)
class CommandGlitches:
    """Each command component is replaced, with probability ``rate``, by one of ``values``."""

    rate: float = 0.05
    values: tuple[float, ...] = (np.nan, np.inf, -np.inf, 1e6, -1e6)


@dataclass(frozen=True)
class CommandStop:
    """The command stream delivers nothing (NaN) from ``start`` for ``duration`` seconds."""

    start: float = 1.0
    duration: float = 1.0


@dataclass(frozen=True)
class NaNRegion:
    """G returns NaN where ``lower <= p <= upper`` (control-space box)."""

    lower: tuple[float, ...] = (0.35, -np.inf)
    upper: tuple[float, ...] = (0.45, np.inf)


CommandFault = CommandGlitches | CommandStop
Fault = FeedbackFault | CommandFault | NaNRegion
Family = Literal["dropouts", "spikes", "stuck", "commands", "map"]


@dataclass(frozen=True)
class FaultSpec:
    """A named fault scenario: the fault, its family and a stable id for seeding."""

    name: str
    family: Family
    fault: Fault
    fault_id: int


FAULTS: tuple[FaultSpec, ...] = (
    FaultSpec("dropout_30pct", "dropouts", Dropouts(0.3), 1),
    FaultSpec("blackout_200ms", "dropouts", Blackout(1.0, 0.2), 2),
    FaultSpec("dead_joint_2s", "dropouts", DeadJoint(1, 1.5, 2.0), 3),
    FaultSpec("spikes_1pct", "spikes", Spikes(0.01, 5.0), 4),
    FaultSpec("stuck_sensor", "stuck", StuckSensor(0, 1.0), 5),
    FaultSpec("command_glitches", "commands", CommandGlitches(), 6),
    FaultSpec("command_stop_1s", "commands", CommandStop(1.0, 1.0), 7),
    FaultSpec("g_nan_region", "map", NaNRegion(), 8),
)


class FaultyPlant:
    """A scenario plant whose feedback passes through a feedback fault.

    Parameters
    ----------
    plant : ScenarioPlant
        The real plant; its true positions (:attr:`actual`) are not affected.
    fault : FeedbackFault
    seed : int or sequence of int
        Entropy of the fault's own generator, restarted at every :meth:`reset`.
    """

    def __init__(self, plant: ScenarioPlant, fault: FeedbackFault, seed: int | list[int]) -> None:
        self.plant = plant
        self.fault = fault
        self.seed = seed
        self.n_joints = plant.n_joints
        self.dt = plant.dt
        self.injected = 0
        self._k = 0
        self._rng = np.random.default_rng(seed)
        self._stuck_value = float("nan")

    def _corrupt(self, feedback: FloatArray) -> FloatArray:
        fault, k = self.fault, self._k
        self._k += 1
        if isinstance(fault, StuckSensor):
            if k * self.dt < fault.start - 1e-9:
                return feedback
            if np.isnan(self._stuck_value):
                self._stuck_value = float(feedback[fault.joint])
            out = feedback.copy()
            out[fault.joint] = self._stuck_value
        else:
            out = fault.corrupt(k, self.dt, feedback, self._rng)
        self.injected += int(np.count_nonzero(out != feedback))
        return out

    def reset(
        self, *, seed: int | np.random.Generator | None = None, posture: ArrayLike | None = None
    ) -> FloatArray:
        self._k, self.injected = 0, 0
        self._rng = np.random.default_rng(self.seed)
        self._stuck_value = float("nan")
        return self._corrupt(self.plant.reset(seed=seed, posture=posture))

    def step(self, command: ArrayLike) -> FloatArray:
        return self._corrupt(self.plant.step(command))

    @property
    def actual(self) -> FloatArray:
        return self.plant.actual

    def set_object(self, contact: ArrayLike | None) -> None:
        self.plant.set_object(contact)

    def hold(self, joints: tuple[int, ...], positions: ArrayLike) -> None:
        self.plant.hold(joints, positions)

    def release(self) -> None:
        self.plant.release()


def inject_commands(
    scenario: Scenario, fault: CommandFault, rng: np.random.Generator
) -> tuple[Scenario, int]:
    """The scenario with its command stream ``(T, M)`` corrupted, and how many entries changed."""
    commands = scenario.commands.copy()
    if isinstance(fault, CommandGlitches):
        hit = rng.random(commands.shape) < fault.rate
        choice = rng.integers(len(fault.values), size=commands.shape)
        commands[hit] = np.asarray(fault.values)[choice[hit]]
        count = int(hit.sum())
    else:
        rows = np.array([_during(k, scenario.dt, fault.start, fault.duration) for k in range(len(commands))])
        commands[rows] = np.nan
        count = int(rows.sum()) * commands.shape[1]
    return replace(scenario, name=f"{scenario.name}_faulty", commands=commands), count


class NaNRegionSynergy(SynergyMap):
    """``base`` everywhere except on the box ``region``, where G and its Jacobian are NaN."""

    def __init__(self, base: SynergyMap, region: NaNRegion) -> None:
        self.base = base
        self.region = Box(np.asarray(region.lower, dtype=float), np.asarray(region.upper, dtype=float))
        if self.region.dim != base.n_controls:
            raise ValueError(f"region: has {self.region.dim} coordinates, G has M={base.n_controls}")
        self.joint_names = base.joint_names

    @property
    def n_controls(self) -> int:
        return self.base.n_controls

    @property
    def n_joints(self) -> int:
        return self.base.n_joints

    @property
    def control_box(self) -> Box:
        return self.base.control_box

    @property
    def joint_limits(self) -> Box:
        return self.base.joint_limits

    def __call__(self, p: FloatArray) -> FloatArray:
        q = np.asarray(self.base(p), dtype=np.float64)
        return np.full_like(q, np.nan) if self.region.contains(p) else q

    def jacobian(self, p: FloatArray) -> FloatArray:
        jac = np.asarray(self.base.jacobian(p), dtype=np.float64)
        return np.full_like(jac, np.nan) if self.region.contains(p) else jac
