"""The project's MPL hands as in-process plants for the runtime and the simulated vMPL.

The kinematic hand is :func:`sshc.plants.hands.mpl_hand` closing along control dimension 0 of
the synergy space (the path of :func:`sshc.scenarios.tasks.mpl_task`); its object is the grasp
scenario's (index and middle flexion stopped at 35 % of the path), the release scenario's (every
moving joint stopped at 50 %) or none. The physics hand is the MuJoCo MPL-like hand
(:class:`sshc.sim.plant.MujocoHand`, needs ``mujoco``) with its cylinder.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from sshc._validate import FloatArray
from sshc.scenarios.hands import HandTask
from sshc.synergy.base import SynergyMap

__all__ = ["make_plant", "mpl_grasp_task"]


def mpl_grasp_task(g: SynergyMap) -> HandTask:
    """The MPL grasp task of ``g``: open at 0, closing along ``e_0``
    (as :func:`~sshc.scenarios.tasks.mpl_task` builds it)."""
    m = g.n_controls
    closed = np.zeros(m)
    closed[0] = 1.0
    hold = np.full(m, 0.1)
    hold[0] = 0.4
    return HandTask("mpl runtime", "mpl", g, np.zeros(m), closed, hold)


def make_plant(
    g: SynergyMap, *, physics: bool, obj: str, noise_sd: float, seed: int, dt: float
) -> tuple[Any, FloatArray]:
    """A reset plant with its object placed, and its first feedback ``(20,)``.

    Parameters
    ----------
    g : SynergyMap
        A map onto the 20 MPL hand joints.
    physics : bool
        The MuJoCo hand instead of the kinematic one.
    obj : {"grasp", "release", "none"}
    noise_sd : float
        Feedback noise, rad.
    seed : int
        Seed of the feedback noise.
    dt : float
        The plant's sample interval, s.
    """
    task = mpl_grasp_task(g)
    start = task.synergy.joint_limits.clip(np.asarray(g(task.open_position), dtype=np.float64))
    if physics:
        from sshc.sim.plant import MujocoHand
        from sshc.sim.setups import mpl_cylinder

        objects = () if obj == "none" else (mpl_cylinder(),)
        hand = MujocoHand(objects=objects, noise_sd=noise_sd, dt=dt, open_posture=start)
        return hand, hand.reset(seed=seed, posture=start)
    plant = task.plant(noise_sd=noise_sd)
    feedback = plant.reset(seed=seed, posture=start)
    contact = {"grasp": task.contact, "release": task.release_contact, "none": None}[obj]
    plant.set_object(contact)
    return plant, feedback
