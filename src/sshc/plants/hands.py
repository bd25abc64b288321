"""High-DoF kinematic hands: the MPL hand (20 joints) and GraspIt!'s 20-DoF human hand, in radians.

Both are :class:`~sshc.plants.kinematic.KinematicHand` instances with the paper's servo (a causal
7-sample box-car, group delay 3 samples = the SSHC's ``d_c``), additive Gaussian feedback noise
(sd 0.05 rad by default) and a one-sample feedback delay. Every joint can meet an object at its own
contact angle (NaN: that joint touches nothing); scenarios place the object per trial with
``set_object``. The closing direction of each joint is read off the synergy map: the sign of
``dG/dp`` along the path from the map's open position to its closed position.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from sshc._validate import FloatArray
from sshc.plants.kinematic import KinematicHand
from sshc.synergy.base import Box, SynergyMap
from sshc.synergy.eigengrasp import HUMAN_HAND_JOINT_NAMES, human_hand_limits_box
from sshc.synergy.mpl import MPL_HAND_JOINT_NAMES, mpl_hand_limits_box

__all__ = [
    "DEFAULT_NOISE_SD",
    "SERVO_BOXCAR",
    "closing_directions",
    "human20_hand",
    "mpl_hand",
    "synergy_hand",
]

#: Feedback noise standard deviation of the high-DoF hands, radians.
DEFAULT_NOISE_SD = 0.05
#: The paper's servo: a 7-sample causal box-car (group delay 3 samples).
SERVO_BOXCAR = 7


def closing_directions(
    g: SynergyMap, open_position: ArrayLike, closed_position: ArrayLike, *, samples: int = 21
) -> FloatArray:
    """Per-joint closing direction (+1 or -1), shape ``(N,)``, from the synergy map.

    The sign of the joint's net change ``G(closed) - G(open)``; where that is zero (a joint the
    path leaves where it was), the sign of the directional derivative ``dG/dp . (closed - open)``
    summed over ``samples`` points of the path; where that too is zero, +1 (flexion positive).

    Parameters
    ----------
    g : SynergyMap
    open_position, closed_position : array_like, shape (M,)
        The ends of the closing path in control space.
    samples : int
        Points on the path at which the derivative is taken for joints without net change.
    """
    p0 = g.check_position(open_position, "open_position")
    p1 = g.check_position(closed_position, "closed_position")
    net = np.asarray(g(p1), dtype=np.float64) - np.asarray(g(p0), dtype=np.float64)
    step = p1 - p0
    slope = np.zeros(g.n_joints)
    for t in np.linspace(0.0, 1.0, samples):
        p = p0 + t * step
        jac = np.asarray(g.jacobian(p), dtype=np.float64)
        slope += jac @ step
    tiny = 1e-12
    sign = np.where(np.abs(net) > tiny, np.sign(net), np.sign(slope))
    return np.where(np.abs(sign) > 0.0, sign, 1.0)


def synergy_hand(
    g: SynergyMap,
    joint_range: Box,
    *,
    open_position: ArrayLike | None = None,
    closed_position: ArrayLike | None = None,
    contact: ArrayLike | None = None,
    noise_sd: float = DEFAULT_NOISE_SD,
    extra_delay: int = 0,
    feedback_delay: int = 1,
    dt: float = 0.02,
) -> KinematicHand:
    """A :class:`KinematicHand` whose joints are G's outputs, closing the way G closes.

    Parameters
    ----------
    g : SynergyMap
        Supplies the joint names, the open posture ``G(open_position)`` and the closing directions.
    joint_range : Box
        Mechanical range, shape ``(N,)`` each, radians; the hand never leaves it.
    open_position : array_like, shape (M,), optional
        Default: the control box's nearest point to 0.
    closed_position : array_like, shape (M,), optional
        Default: ``open_position`` with coordinate 0 moved to the box's upper bound.
    contact : array_like, shape (N,), optional
        Object contact angle per joint, NaN for none; ``None`` for no object.
    noise_sd : float
        Feedback noise standard deviation, radians.
    extra_delay, feedback_delay : int
        Extra pure servo delay and feedback delay, samples.
    dt : float
        Sample interval, s.
    """
    box = g.control_box
    p_open = box.clip(np.zeros(g.n_controls)) if open_position is None else g.check_position(open_position)
    if closed_position is None:
        p_closed = p_open.copy()
        p_closed[0] = box.upper[0]
    else:
        p_closed = g.check_position(closed_position, "closed_position")
    if joint_range.dim != g.n_joints:
        raise ValueError(f"joint_range: has {joint_range.dim} coordinates, the map has N={g.n_joints}")
    return KinematicHand(
        open_posture=joint_range.clip(np.asarray(g(p_open), dtype=np.float64)),
        closing_direction=closing_directions(g, p_open, p_closed),
        joint_range=joint_range,
        noise_sd=noise_sd,
        dt=dt,
        boxcar=SERVO_BOXCAR,
        extra_delay=extra_delay,
        feedback_delay=feedback_delay,
        contact=contact,
        joint_names=g.joint_names,
    )


def _check_names(g: SynergyMap, names: tuple[str, ...], hand: str) -> None:
    if g.n_joints != len(names) or tuple(g.joint_names) != names:
        raise ValueError(f"{hand}: the synergy map's joints are not the {len(names)} {hand} joints")


def mpl_hand(
    g: SynergyMap,
    *,
    open_position: ArrayLike | None = None,
    closed_position: ArrayLike | None = None,
    contact: ArrayLike | None = None,
    noise_sd: float = DEFAULT_NOISE_SD,
    extra_delay: int = 0,
    feedback_delay: int = 1,
) -> KinematicHand:
    """The MPL hand: 20 joints in MiniVIE order, the default MPL limits in radians.

    ``g`` must output the 20 MPL hand joints (a ROC map); see :func:`synergy_hand` for the rest.
    """
    _check_names(g, MPL_HAND_JOINT_NAMES, "MPL hand")
    return synergy_hand(
        g,
        mpl_hand_limits_box(),
        open_position=open_position,
        closed_position=closed_position,
        contact=contact,
        noise_sd=noise_sd,
        extra_delay=extra_delay,
        feedback_delay=feedback_delay,
    )


def human20_hand(
    g: SynergyMap,
    *,
    open_position: ArrayLike | None = None,
    closed_position: ArrayLike | None = None,
    contact: ArrayLike | None = None,
    noise_sd: float = DEFAULT_NOISE_SD,
    extra_delay: int = 0,
    feedback_delay: int = 1,
) -> KinematicHand:
    """GraspIt!'s 20-DoF human hand: joints d0..d19, the model's joint ranges in radians.

    ``g`` must output those 20 joints (an eigengrasp map); see :func:`synergy_hand` for the rest.
    """
    _check_names(g, HUMAN_HAND_JOINT_NAMES, "human hand")
    return synergy_hand(
        g,
        human_hand_limits_box(),
        open_position=open_position,
        closed_position=closed_position,
        contact=contact,
        noise_sd=noise_sd,
        extra_delay=extra_delay,
        feedback_delay=feedback_delay,
    )
