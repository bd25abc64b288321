"""Closed-loop simulation of B trials at once: one batched controller on one batched hand.

:func:`simulate_batched` is :func:`~sshc.scenarios.simulate.simulate` with a leading batch axis:
member ``b`` is the run with seed ``seeds[b]``, and its :class:`~sshc.scenarios.simulate.Trajectory`
agrees with the single run to rounding (the plant's noise is bit for bit the same; the controllers
agree to rounding, see :mod:`sshc.controllers.batched`). :func:`batched_trajectories` decides whether
a (controller, plant) pair can be batched and does it, so that callers can fall back to the loop.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike

from sshc.controllers.batched import BatchedController, batched_controller
from sshc.plants.batched import BatchedKinematicHand
from sshc.plants.kinematic import KinematicHand
from sshc.scenarios.simulate import Scenario, Trajectory

__all__ = ["batched_trajectories", "simulate_batched"]

Seed = int | Sequence[int] | np.random.Generator


def simulate_batched(
    controller: BatchedController,
    plant: BatchedKinematicHand,
    scenario: Scenario,
    seeds: Sequence[Seed],
    *,
    pushed: ArrayLike | None = None,
) -> list[Trajectory]:
    """Run B trials of ``scenario``: member ``b``'s plant noise comes from ``seeds[b]``.

    Parameters
    ----------
    controller : BatchedController
        B controllers (reset here to the scenario's start).
    plant : BatchedKinematicHand
        B hands (reset here).
    scenario : Scenario
    seeds : sequence of int, entropy sequence or Generator
        One per member.
    pushed : array_like of bool, shape (B,), optional
        Which members the scenario's pushes act on (default all); the others run the same scenario
        without them (the paired reference of a push trial).

    Returns
    -------
    list of Trajectory
        One per member, each time-major as :func:`~sshc.scenarios.simulate.simulate` returns it.
    """
    b = len(seeds)
    if controller.size != b or plant.size != b:
        raise ValueError(f"seeds: {b} trials, but controller.size={controller.size}, plant.size={plant.size}")
    g = controller.synergy
    n_steps, n = scenario.n_steps, g.n_joints
    mask = np.ones(b, dtype=bool) if pushed is None else np.asarray(pushed, dtype=bool)
    if mask.shape != (b,):
        raise ValueError(f"pushed: expected a boolean mask of shape ({b},), got {mask.shape}")
    feedback = plant.reset(seeds=seeds, posture=g(scenario.start_position), n_steps=n_steps)
    plant.set_object(scenario.contact)
    controller.reset(scenario.start_position)
    out = {k: np.empty((b, n_steps, n)) for k in ("joint_command", "actual", "feedback")}
    position = np.empty((b, n_steps, g.n_controls))
    starts = {round(p.start / scenario.dt): p for p in scenario.pushes}
    stops = {round(p.stop / scenario.dt) for p in scenario.pushes}
    commands = np.broadcast_to(scenario.commands[:, None, :], (n_steps, b, g.n_controls))
    for k in range(n_steps):
        if k in stops:
            plant.release(mask)
        if k in starts:
            push = starts[k]
            joints = list(push.joints)
            plant.hold(push.joints, plant.actual[:, joints] + np.asarray(push.offsets), mask)
        out["feedback"][:, k] = feedback
        command = controller.step(feedback, commands[k])
        feedback = plant.step(command)
        out["joint_command"][:, k] = command
        out["actual"][:, k] = plant.actual
        position[:, k] = controller.position
    return [
        Trajectory(
            scenario.time,
            scenario.commands,
            joint_command=out["joint_command"][i],
            actual=out["actual"][i],
            feedback=out["feedback"][i],
            position=position[i],
        )
        for i in range(b)
    ]


def batched_trajectories(
    controller: object,
    plant: object,
    scenario: Scenario,
    seeds: Sequence[Seed],
    *,
    pushed: ArrayLike | None = None,
) -> list[Trajectory] | None:
    """:func:`simulate_batched` for a single controller and plant, or None if they cannot be batched.

    Batched: a :class:`~sshc.plants.kinematic.KinematicHand` (exactly that class) with a controller
    that :func:`~sshc.controllers.batched.batched_controller` knows. The given controller and plant
    are only read (their settings), never stepped.
    """
    if type(plant) is not KinematicHand or not isinstance(plant, KinematicHand):
        return None
    bcontroller = batched_controller(controller, len(seeds))
    if bcontroller is None:
        return None
    return simulate_batched(
        bcontroller, BatchedKinematicHand(plant, len(seeds)), scenario, seeds, pushed=pushed
    )
