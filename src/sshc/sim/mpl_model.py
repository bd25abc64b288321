"""The MPL-like hand as an MJCF model: 20 hinge joints in MiniVIE order, compliant servos.

:func:`mpl_hand_xml` writes the model of a :class:`~sshc.sim.mpl_params.HandParams` with its
objects (pure text; no MuJoCo needed), :func:`build_model` compiles it. Each joint has one
position actuator (``kp`` N m/rad, force limited, ``kv`` from the servo time constant) and one
joint-angle sensor, both in MiniVIE order; contacts happen only between the hand and objects
(and objects and the floor), never between two hand parts.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike
from scipy.spatial.transform import Rotation

from sshc._validate import FloatArray
from sshc.sim.mpl_params import (
    DEFAULT_FORCE_LIMIT,
    DEFAULT_KP,
    FINGER_RGBA,
    FINGERS,
    PRESENT_DAMPING,
    PRESENT_ROT_DAMPING,
    PRESENT_STIFFNESS,
    SKIN_RGBA,
    FingerGeometry,
    HandParams,
    ObjectKind,
    ObjectSpec,
    ThumbGeometry,
    slot_object,
)
from sshc.synergy.mpl import MPL_HAND_JOINT_NAMES, MPL_HAND_LIMITS_RAD

if TYPE_CHECKING:
    import mujoco

__all__ = [
    "DEFAULT_FORCE_LIMIT",
    "DEFAULT_KP",
    "FINGERS",
    "PRESENT_DAMPING",
    "PRESENT_ROT_DAMPING",
    "PRESENT_STIFFNESS",
    "FingerGeometry",
    "HandParams",
    "ObjectKind",
    "ObjectSpec",
    "ThumbGeometry",
    "build_model",
    "mpl_hand_xml",
    "palm_to_world",
    "slot_object",
]


def _fmt(values: Sequence[float] | np.ndarray) -> str:
    return " ".join(f"{float(v):.6g}" for v in values)


def _quat(euler_deg: Sequence[float]) -> FloatArray:
    """MuJoCo quaternion ``(w, x, y, z)`` of extrinsic x-y-z Euler angles in degrees."""
    x, y, z, w = Rotation.from_euler("xyz", euler_deg, degrees=True).as_quat()
    return np.array([w, x, y, z])


def palm_to_world(
    params: HandParams, point: ArrayLike, euler_deg: Sequence[float] = (0.0, 0.0, 0.0)
) -> tuple[FloatArray, FloatArray]:
    """World position (3,) and quaternion (4,) of a pose given in the palm frame."""
    palm = Rotation.from_euler("xyz", params.palm_euler_deg, degrees=True)
    local = Rotation.from_euler("xyz", euler_deg, degrees=True)
    pos = np.asarray(params.palm_pos) + palm.apply(np.asarray(point, dtype=np.float64))
    x, y, z, w = (palm * local).as_quat()
    return pos, np.array([w, x, y, z])


def _segment(name: str, joint: str, pos: Sequence[float], length: float, radius: float, inner: str) -> str:
    lo, hi = MPL_HAND_LIMITS_RAD[MPL_HAND_JOINT_NAMES.index(joint)]
    return (
        f'<body name="{name}" pos="{_fmt(pos)}">'
        f'<joint name="{joint}" axis="1 0 0" range="{lo:.12g} {hi:.12g}"/>'
        f'<geom name="{name}" class="hand" fromto="0 0 0 0 {length:.6g} 0" size="{radius:.6g}" '
        f'rgba="{FINGER_RGBA.get(name.split("_")[0], SKIN_RGBA)}"/>'
        f"{inner}</body>"
    )


def _finger(name: str, geo: FingerGeometry) -> str:
    l1, l2, l3 = geo.lengths
    r = geo.radius
    tip = f'<site name="{name}_tip" pos="0 {l3:.6g} 0" size="{0.5 * r:.6g}"/>'
    dist = _segment(f"{name}_distal", f"{name.upper()}_DIP", (0, l2, 0), l3, 0.95 * r, tip)
    mid = _segment(f"{name}_middle", f"{name.upper()}_PIP", (0, l1, 0), l2, r, dist)
    prox = _segment(f"{name}_proximal", f"{name.upper()}_MCP", (0, 0, 0), l1, r, mid)
    lo, hi = MPL_HAND_LIMITS_RAD[MPL_HAND_JOINT_NAMES.index(f"{name.upper()}_AB_AD")]
    return (
        f'<body name="{name}_base" pos="{_fmt(geo.base)}">'
        f'<joint name="{name.upper()}_AB_AD" axis="0 0 1" range="{lo:.12g} {hi:.12g}"/>'
        f'<geom class="hand" type="sphere" size="{r:.6g}"/>{prox}</body>'
    )


def _thumb_axes(thumb: ThumbGeometry) -> str:
    yaw, pitch = np.deg2rad(thumb.rest_yaw_deg), np.deg2rad(thumb.rest_pitch_deg)
    y_axis = np.array([np.cos(yaw) * np.cos(pitch), np.sin(yaw) * np.cos(pitch), np.sin(pitch)])
    z_axis = np.array([0.0, 0.0, 1.0]) - np.sin(pitch) * y_axis
    z_axis /= np.linalg.norm(z_axis)
    x_axis = np.cross(y_axis, z_axis)
    roll = np.deg2rad(thumb.rest_roll_deg)
    x_axis = np.cos(roll) * x_axis - np.sin(roll) * z_axis
    return _fmt(np.concatenate([x_axis, y_axis]))


def _thumb(thumb: ThumbGeometry) -> str:
    l1, l2, l3 = thumb.lengths
    r = thumb.radius
    tip = f'<site name="thumb_tip" pos="0 {l3:.6g} 0" size="{0.5 * r:.6g}"/>'
    dist = _segment("thumb_distal", "THUMB_DIP", (0, l2, 0), l3, 0.9 * r, tip)
    prox = _segment("thumb_proximal", "THUMB_MCP", (0, l1, 0), l2, 0.95 * r, dist)
    lo_fe, hi_fe = MPL_HAND_LIMITS_RAD[MPL_HAND_JOINT_NAMES.index("THUMB_CMC_FE")]
    meta = (
        f'<body name="thumb_metacarpal" xyaxes="{_thumb_axes(thumb)}">'
        f'<joint name="THUMB_CMC_FE" axis="1 0 0" range="{lo_fe:.12g} {hi_fe:.12g}"/>'
        f'<geom name="thumb_metacarpal" class="hand" fromto="0 0 0 0 {l1:.6g} 0" size="{r:.6g}" '
        f'rgba="{FINGER_RGBA["thumb"]}"/>'
        f"{prox}</body>"
    )
    lo, hi = MPL_HAND_LIMITS_RAD[MPL_HAND_JOINT_NAMES.index("THUMB_CMC_AB_AD")]
    return (
        f'<body name="thumb_base" pos="{_fmt(thumb.root)}">'
        f'<joint name="THUMB_CMC_AB_AD" axis="{_fmt(thumb.ab_axis)}" range="{lo:.12g} {hi:.12g}"/>'
        f'<geom class="hand" type="sphere" size="{r:.6g}"/>{meta}</body>'
    )


def _object(params: HandParams, obj: ObjectSpec) -> str:
    pos, quat = palm_to_world(params, obj.pos, obj.euler_deg)
    common = f'class="object" friction="{obj.friction:.6g} 0.005 0.0001"'
    s = obj.size
    if obj.kind == "sphere":
        geoms = f'<geom name="{obj.name}" type="sphere" size="{s[0]:.6g}" {common}/>'
    elif obj.kind == "cylinder":
        geoms = f'<geom name="{obj.name}" type="cylinder" size="{s[0]:.6g} {s[1]:.6g}" {common}/>'
    elif obj.kind == "block":
        geoms = f'<geom name="{obj.name}" type="box" size="{_fmt(s)}" {common}/>'
    else:
        hx, hy, hz, step_h, step_x = s
        if not -hx < step_x < hx or step_h <= 0:
            raise ValueError("slot: step_x must lie inside the block and step_height must be positive")
        half_w = 0.5 * (step_x + hx)
        centre = (-hx + half_w, 0.0, hz + 0.5 * step_h)
        geoms = (
            f'<geom name="{obj.name}" type="box" size="{_fmt((hx, hy, hz))}" {common}/>'
            f'<geom name="{obj.name}_step" type="box" pos="{_fmt(centre)}" '
            f'size="{_fmt((half_w, hy, 0.5 * step_h))}" {common}/>'
        )
    joint = "" if obj.fixed else f'<freejoint name="{obj.name}_free"/>'
    gravcomp = ""
    if obj.presented and not obj.fixed:
        # Three slides (fixed world directions: they come before the ball) with springs to the
        # presented pose, then a free rotation; the plant drops springs and weight at let-go.
        joint = (
            "".join(
                f'<joint name="{obj.name}_slide{i}" type="slide" axis="{axis}" '
                f'stiffness="{PRESENT_STIFFNESS:g}" damping="{PRESENT_DAMPING:g}" armature="0"/>'
                for i, axis in enumerate(_world_axes_in(quat))
            )
            + f'<joint name="{obj.name}_ball" type="ball" damping="{PRESENT_ROT_DAMPING:g}" armature="0"/>'
        )
        gravcomp = ' gravcomp="1"'
    inertial = (
        "" if obj.fixed else f'<inertial pos="0 0 0" mass="{obj.mass:.6g}" diaginertia="{_inertia(obj)}"/>'
    )
    head = f'<body name="{obj.name}" pos="{_fmt(pos)}" quat="{_fmt(quat)}"{gravcomp}>'
    return f"{head}{joint}{inertial}{geoms}</body>"


def _world_axes_in(quat: FloatArray) -> list[str]:
    """The world x, y, z axes expressed in a body frame of orientation ``quat`` (w, x, y, z)."""
    w, x, y, z = quat
    rot = Rotation.from_quat([x, y, z, w])
    return [_fmt(rot.inv().apply(e)) for e in np.eye(3)]


def _inertia(obj: ObjectSpec) -> str:
    """Diagonal inertia of the object's bounding shape with its mass (solid, uniform)."""
    m, s = obj.mass, obj.size
    if obj.kind == "sphere":
        return _fmt([0.4 * m * s[0] ** 2] * 3)
    if obj.kind == "cylinder":
        r, h = s[0], 2 * s[1]
        side = m * (3 * r**2 + h**2) / 12
        return _fmt([side, side, 0.5 * m * r**2])
    hx, hy, hz = s[:3]
    return _fmt([m * (hy**2 + hz**2) / 3, m * (hx**2 + hz**2) / 3, m * (hx**2 + hy**2) / 3])


def mpl_hand_xml(params: HandParams | None = None, objects: Sequence[ObjectSpec] = ()) -> str:
    """The MJCF text of the MPL-like hand with ``objects``; pure (no MuJoCo needed).

    Returns
    -------
    str
        A complete ``<mujoco>`` model: palm welded to the world at ``params.palm_pos``, 20 hinge
        joints / position actuators / ``jointpos`` sensors in MiniVIE order, a floor, the objects.
    """
    p = HandParams() if params is None else params
    names = [o.name for o in objects]
    if len(set(names)) != len(names):
        raise ValueError(f"objects: names must be unique, got {names}")
    palm_quat = _quat(p.palm_euler_deg)
    hx, hy, hz = p.palm_half
    fingers = "".join(_finger(name, p.fingers[name]) for name in FINGERS[:4])
    actuators = "".join(
        f'<position name="{j}" joint="{j}" kp="{kp:.6g}" kv="{kp * p.servo_tau:.6g}" '
        f'ctrlrange="{lo:.12g} {hi:.12g}" forcerange="{-f:.6g} {f:.6g}"/>'
        for j, kp, f, (lo, hi) in zip(
            MPL_HAND_JOINT_NAMES, p.kp, p.force_limit, MPL_HAND_LIMITS_RAD, strict=True
        )
    )
    sensors = "".join(f'<jointpos name="{j}_pos" joint="{j}"/>' for j in MPL_HAND_JOINT_NAMES)
    return (
        '<mujoco model="mpl_like_hand">'
        '<compiler angle="radian" autolimits="true"/>'
        f'<option timestep="{p.timestep:.6g}" integrator="implicitfast"/>'
        '<visual><headlight ambient="0.35 0.35 0.35" diffuse="0.7 0.7 0.7"/></visual>'
        "<default>"
        f'<joint damping="{p.joint_damping:.6g}" armature="{p.armature:.6g}"/>'
        f'<default class="hand"><geom type="capsule" contype="1" conaffinity="2" density="{p.density:.6g}" '
        f'friction="{p.friction:.6g} 0.005 0.0001" rgba="{SKIN_RGBA}"/></default>'
        '<default class="object"><geom contype="2" conaffinity="1" density="0" rgba="0.25 0.5 0.85 1"/>'
        "</default>"
        '<position forcelimited="true" ctrllimited="true"/>'
        "</default>"
        '<worldbody><geom name="floor" type="plane" size="1 1 0.05" contype="1" conaffinity="2" '
        'rgba="0.8 0.8 0.8 1"/><light pos="0.3 -0.3 1.2" dir="-0.25 0.25 -1" diffuse="0.5 0.5 0.5"/>'
        f'<body name="palm" pos="{_fmt(p.palm_pos)}" quat="{_fmt(palm_quat)}">'
        f'<geom name="palm" class="hand" type="box" pos="0 {hy:.6g} {-hz:.6g}" size="{_fmt((hx, hy, hz))}"/>'
        f"{fingers}{_thumb(p.thumb)}</body>"
        f"{''.join(_object(p, o) for o in objects)}</worldbody>"
        f"<actuator>{actuators}</actuator><sensor>{sensors}</sensor></mujoco>"
    )


def build_model(params: HandParams | None = None, objects: Sequence[ObjectSpec] = ()) -> mujoco.MjModel:
    """Compile :func:`mpl_hand_xml` with MuJoCo (imported here, so the rest needs no MuJoCo)."""
    import mujoco

    return mujoco.MjModel.from_xml_string(mpl_hand_xml(params, objects))
