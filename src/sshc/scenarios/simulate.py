"""Closed-loop simulation of one controller on one plant through one scenario.

:func:`closed_loop` is the loop itself, shared with the physics-simulated hands
(:func:`sshc.sim.runs.run_scenario`); :func:`simulate` runs it through a :class:`Scenario`.

This is the reference; :func:`sshc.scenarios.batched.simulate_batched` runs many seeded trials of
one scenario at once and agrees with it to rounding.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import NamedTuple, Protocol

import numpy as np
from numpy.typing import ArrayLike

from sshc._validate import FloatArray
from sshc.controllers.base import Controller
from sshc.plants.contract import Plant

__all__ = ["PosedPlant", "Push", "Scenario", "ScenarioPlant", "Trajectory", "closed_loop", "simulate"]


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


class PosedPlant(Plant, Protocol):
    """A plant that can start at rest at a given posture (what :func:`closed_loop` needs)."""

    def reset(
        self, *, seed: int | np.random.Generator | None = None, posture: ArrayLike | None = None
    ) -> FloatArray: ...


class ScenarioPlant(PosedPlant, Protocol):
    """A plant a scenario can place objects on and push."""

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


def closed_loop(
    controller: Controller,
    plant: PosedPlant,
    commands: FloatArray,
    start_position: FloatArray,
    seed: int | np.random.Generator,
    *,
    on_reset: Callable[[], None] | None = None,
    before_step: Callable[[int], None] | None = None,
    after_step: Callable[[int], None] | None = None,
) -> dict[str, FloatArray]:
    """The loop every study runs: ``plant`` reset at ``G(start_position)`` with noise from ``seed``
    (then ``on_reset()``), ``controller`` reset at ``start_position``, then for each command row
    ``k`` of ``commands`` ``(T, M)``: ``before_step(k)`` (the scenario's events), one controller
    step on the feedback, one plant step on its joint command, ``after_step(k)`` (extra recordings).

    Returns ``joint_command``, ``actual``, ``feedback`` ``(T, N)`` and ``position`` ``(T, M)``,
    time-major as :class:`Trajectory` has them.
    """
    g = controller.synergy
    n_steps, n = commands.shape[0], g.n_joints
    feedback = plant.reset(seed=seed, posture=g(start_position))
    if on_reset is not None:
        on_reset()
    controller.reset(start_position)
    out: dict[str, FloatArray] = {k: np.empty((n_steps, n)) for k in ("joint_command", "actual", "feedback")}
    out["position"] = np.empty((n_steps, g.n_controls))
    for k in range(n_steps):
        if before_step is not None:
            before_step(k)
        out["feedback"][k] = feedback
        command = controller.step(feedback, commands[k])
        feedback = plant.step(command)
        out["joint_command"][k] = command
        out["actual"][k] = plant.actual
        out["position"][k] = controller.position
        if after_step is not None:
            after_step(k)
    return out


def simulate(
    controller: Controller, plant: ScenarioPlant, scenario: Scenario, seed: int | np.random.Generator
) -> Trajectory:
    """Run ``controller`` on ``plant`` through ``scenario``; the plant's noise comes from ``seed``."""
    starts = {round(p.start / scenario.dt): p for p in scenario.pushes}
    stops = {round(p.stop / scenario.dt) for p in scenario.pushes}

    def events(k: int) -> None:
        if k in stops:
            plant.release()
        if k in starts:
            push = starts[k]
            plant.hold(push.joints, plant.actual[list(push.joints)] + np.asarray(push.offsets))

    out = closed_loop(
        controller,
        plant,
        scenario.commands,
        scenario.start_position,
        seed,
        on_reset=lambda: plant.set_object(scenario.contact),
        before_step=events,
    )
    return Trajectory(scenario.time, scenario.commands, **out)
