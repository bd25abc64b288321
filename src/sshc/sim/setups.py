"""The hands the physics-simulated scenarios run on, and the scenarios' settings.

A :class:`HandSetup` bundles a hand (plant factory), its control space, its objects (palm frame)
and the direction of the pull test: the MuJoCo hands' task, as
:class:`~sshc.scenarios.hands.HandTask` is the kinematic 20-joint hands'. :func:`mpl_setup` is the
MPL-like hand with the 2-D ROC space of :func:`~sshc.sim.synergies.mpl_pinch_synergy`;
:func:`sshc.sim.shadow.shadow_setup` the Shadow hand. :class:`SimConfig` holds the noise, timing,
speeds and forces of the scenarios of :mod:`sshc.sim.scenarios`.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict, dataclass, field
from typing import Any

from sshc.controllers.sshc import default_features, describe_features
from sshc.scenarios.hands import HAND_Q_P_SCALE
from sshc.sim.mpl_model import FINGERS, ObjectSpec, slot_object
from sshc.sim.plant import MujocoHand
from sshc.synergy.base import SynergyMap

__all__ = ["HandSetup", "SimConfig", "mpl_cylinder", "mpl_setup"]


@dataclass(frozen=True)
class SimConfig:
    """Noise, timing (s), speeds (control units per s), forces (N) and torques (N m) of the scenarios.

    ``time_scale`` stretches or shortens every phase (tests use short horizons).
    """

    noise_sd: float = 0.05
    feedback_delay: int = 1
    dt: float = 0.02
    seed: int = 0
    q_p_scale: float = HAND_Q_P_SCALE
    closing_speed: float = 0.5
    separation_speed: float = 2.0
    hold_closing: float = 0.05
    pinch_s: float = 2.4
    full_s: float = 1.2
    hold_s: float = 1.0
    pull_close_s: float = 2.0
    pull_force: float = 2.0
    pull_s: float = 1.0
    push_position: tuple[float, ...] = (0.4, 0.0)
    push_torque: float = 0.3
    push_s: float = 1.0
    after_push_s: float = 1.5
    squeeze_s: float = 1.0
    open_speed: float = 1.0
    time_scale: float = 1.0

    def as_dict(self) -> dict[str, object]:
        """Plain dictionary (JSON-ready), with the features the SSHC runs with."""
        return asdict(self) | {"features": {"sshc": describe_features(default_features())}}

    def n(self, seconds: float) -> int:
        """Samples in ``seconds`` of scenario time (scaled by ``time_scale``), at least 1."""
        return max(1, round(seconds * self.time_scale / self.dt))


@dataclass(frozen=True)
class HandSetup:
    """A hand to run the scenarios on.

    ``make_plant(objects, noise_sd, feedback_delay, dt)`` builds the plant; ``objects`` maps
    ``"slot"``, ``"cylinder"`` to :class:`ObjectSpec` placements in its palm frame;
    ``pull_direction`` is a world-frame unit vector (toward the fingertips); ``finger_joints``
    maps each finger to its joint indices (for per-finger mismatch); ``stopped_early`` names
    the fingers that the slot object stops before the others (its step); ``pull_close_s``
    overrides :attr:`SimConfig.pull_close_s` (how long the user closes on the cylinder).
    """

    name: str
    synergy: SynergyMap
    make_plant: Callable[..., MujocoHand]
    objects: Mapping[str, ObjectSpec]
    pull_direction: tuple[float, float, float]
    finger_joints: Mapping[str, tuple[int, ...]]
    stopped_early: tuple[str, ...] = ("middle",)
    pull_close_s: float | None = None
    info: Mapping[str, Any] = field(default_factory=dict)


def mpl_cylinder(mass: float = 0.1, friction: float = 1.0) -> ObjectSpec:
    """The pull test's cylinder for the MPL-like hand: 34 mm across, 60 mm long, axis across the palm.

    Held out to the hand (``presented``) 30 mm above the palm, 78 mm from the wrist edge, where the
    "Power Grasp" closing wraps index, ring, little and thumb around it (found by sweeping
    placements with the object mounted and recording which parts touch it).
    """
    return ObjectSpec(
        "cylinder",
        (-0.005, 0.078, 0.030),
        (0.017, 0.030),
        mass=mass,
        friction=friction,
        euler_deg=(0.0, 90.0, 0.0),
        name="cylinder",
        presented=True,
    )


def _mpl_plant(
    objects: Sequence[ObjectSpec], *, noise_sd: float, feedback_delay: int, dt: float
) -> MujocoHand:
    return MujocoHand(objects=objects, noise_sd=noise_sd, feedback_delay=feedback_delay, dt=dt)


def mpl_setup(roc_path: str | os.PathLike[str] | None) -> HandSetup:
    """The MPL-like hand with the control space of :func:`~sshc.sim.synergies.mpl_pinch_synergy`
    read from ``roc_path`` (``mpl_gen3_roc.xml``), or on the project's built-in tables
    (:mod:`sshc.synergy.builtin`) when ``roc_path`` is None."""
    from sshc.sim.synergies import mpl_pinch_synergy
    from sshc.synergy.builtin import BUILTIN_NAME, builtin_roc_tables
    from sshc.synergy.roc import read_roc_tables

    tables = builtin_roc_tables() if roc_path is None else read_roc_tables(roc_path)
    g = mpl_pinch_synergy(tables)
    palm_y = (0.0, 1.0, 0.0)  # the default palm pose is the world's: +y runs toward the fingertips
    return HandSetup(
        name="mpl",
        synergy=g,
        make_plant=_mpl_plant,
        objects={"slot": slot_object(), "cylinder": mpl_cylinder()},
        pull_direction=palm_y,
        finger_joints={f: tuple(range(4 * i, 4 * i + 4)) for i, f in enumerate(FINGERS)},
        info={"synergy": repr(g), "roc_file": BUILTIN_NAME if roc_path is None else os.fspath(roc_path)},
    )
