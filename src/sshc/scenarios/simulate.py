"""Closed-loop simulation of one controller on one plant through one scenario.

This is the reference; :func:`sshc.scenarios.batched.simulate_batched` runs many seeded trials of
one scenario at once and agrees with it to rounding.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import NamedTuple, Protocol

import numpy as np
from numpy.typing import ArrayLike

from sshc._validate import FloatArray
from sshc.controllers.base import Controller
from sshc.plants.contract import Plant

__all__ = ["Push", "Scenario", "ScenarioPlant", "Trajectory", "simulate"]


@dataclass(frozen=True)
class Push:
    """Hold ``joints`` displaced by ``offsets`` from where they are at ``start`` s, until ``stop`` s."""

    start: float
    stop: float
    joints: tuple[int, ...]
    offsets: tuple[float, ...]


@dataclass(frozen=True)
class Scenario:
    """A command sequence with its setting.

    Attributes
    ----------
    name : str
    commands : ndarray, shape (T, M)
        Command velocity ``v_c[k]`` per sample, control-space units per second.
    start_position : ndarray, shape (M,)
        Control-space position at rest at the start; the hand starts at ``G(start_position)``.
    contact : ndarray of shape (N,), or None
        Object contact positions (NaN for joints the object does not stop), or no object.
    pushes : tuple of Push
    dt : float
    """

    name: str
    commands: FloatArray
    start_position: FloatArray
    contact: FloatArray | None = None
    pushes: tuple[Push, ...] = field(default=())
    dt: float = 0.02

    @property
    def n_steps(self) -> int:
        return int(self.commands.shape[0])

    @property
    def time(self) -> FloatArray:
        """Sample times ``k dt``, shape ``(T,)``."""
        return np.arange(self.n_steps) * self.dt


class ScenarioPlant(Plant, Protocol):
    """A plant a scenario can place objects on and push."""

    def reset(
        self, *, seed: int | np.random.Generator | None = None, posture: ArrayLike | None = None
    ) -> FloatArray: ...

    def set_object(self, contact: ArrayLike | None) -> None: ...

    def hold(self, joints: tuple[int, ...], positions: ArrayLike) -> None: ...

    def release(self) -> None: ...


class Trajectory(NamedTuple):
    """What one run recorded, time-major.

    ``time`` (T,), ``commands`` (T, M) the user's velocities, ``joint_command`` (T, N) the
    controller's output ``p'_c``, ``actual`` (T, N) the true joint positions after the step,
    ``feedback`` (T, N) the feedback the controller read, ``position`` (T, M) the controller's
    control-space position behind each command.
    """

    time: FloatArray
    commands: FloatArray
    joint_command: FloatArray
    actual: FloatArray
    feedback: FloatArray
    position: FloatArray


def simulate(
    controller: Controller, plant: ScenarioPlant, scenario: Scenario, seed: int | np.random.Generator
) -> Trajectory:
    """Run ``controller`` on ``plant`` through ``scenario``; the plant's noise comes from ``seed``."""
    g = controller.synergy
    n_steps, n = scenario.n_steps, g.n_joints
    feedback = plant.reset(seed=seed, posture=g(scenario.start_position))
    plant.set_object(scenario.contact)
    controller.reset(scenario.start_position)
    out = {k: np.empty((n_steps, n)) for k in ("joint_command", "actual", "feedback")}
    position = np.empty((n_steps, g.n_controls))
    starts = {round(p.start / scenario.dt): p for p in scenario.pushes}
    stops = {round(p.stop / scenario.dt) for p in scenario.pushes}
    for k in range(n_steps):
        if k in stops:
            plant.release()
        if k in starts:
            push = starts[k]
            plant.hold(push.joints, plant.actual[list(push.joints)] + np.asarray(push.offsets))
        out["feedback"][k] = feedback
        command = controller.step(feedback, scenario.commands[k])
        feedback = plant.step(command)
        out["joint_command"][k] = command
        out["actual"][k] = plant.actual
        position[k] = controller.position
    return Trajectory(scenario.time, scenario.commands, position=position, **out)
