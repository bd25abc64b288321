"""An MPL-like hand generated as an MJCF model: 20 hinge joints in MiniVIE order, compliant servos.

Frame of the palm (metres): ``+y`` runs from the wrist to the knuckles, ``+z`` is the palmar
normal (the palm faces ``+z``), ``+x`` points to the thumb side. The palmar surface is ``z = 0``,
the wrist edge ``y = 0``. Finger flexion is a positive rotation about the finger's ``+x`` axis and
curls the finger toward ``+z``; a positive abduction angle turns a finger toward ``-x``, so the
MPL's ranges (index and middle ``[-20, 0]`` deg, ring and little ``[0, 20]`` deg) spread the
fingers apart. The thumb rises from the palm's radial edge; ``THUMB_CMC_AB_AD`` swings it from
the palm plane toward the palmar side (opposition), the other three thumb joints flex it.

Default dimensions (adult hand, rounded; proximal / middle / distal phalanx lengths in mm):
index 45 / 25 / 20, middle 50 / 30 / 22, ring 47 / 28 / 21, little 37 / 20 / 18, thumb
metacarpal / proximal / distal 45 / 33 / 27; finger radii 9 / 9 / 8.5 / 7.5 mm, thumb 10 mm;
palm 85 x 95 x 25 mm. Segment masses follow from capsules of density 1000 kg/m^3.

Each joint has one position actuator (``kp`` N m/rad, force limited, ``kv`` from a 50 ms
servo time constant) and one joint-angle sensor, both in MiniVIE order. Contacts happen only
between the hand and objects (and objects and the floor), never between two hand parts.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Literal

import numpy as np
from numpy.typing import ArrayLike
from scipy.spatial.transform import Rotation

from sshc._validate import FloatArray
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
    "ObjectSpec",
    "ThumbGeometry",
    "build_model",
    "mpl_hand_xml",
    "palm_to_world",
    "slot_object",
]

#: Finger names in MiniVIE order; joint ``4 i + k`` belongs to finger ``i``.
FINGERS: tuple[str, ...] = ("index", "middle", "ring", "little", "thumb")

#: Servo stiffness per joint, N m/rad, MiniVIE order: abduction, MCP, PIP, DIP per finger;
#: thumb CMC abduction, CMC flexion, MCP, IP.
DEFAULT_KP: tuple[float, ...] = (1.0, 2.0, 1.5, 1.0) * 4 + (3.0, 3.0, 1.5, 1.0)
#: Servo torque limit per joint, N m (a 0.6 N m MCP gives about 6 N at a 10 cm fingertip).
DEFAULT_FORCE_LIMIT: tuple[float, ...] = (0.3, 0.6, 0.4, 0.25) * 4 + (1.0, 0.8, 0.5, 0.25)

#: A presented object hangs on springs (N/m) with damping (N s/m, N m s/rad) until let go.
PRESENT_STIFFNESS = 200.0
PRESENT_DAMPING = 2.0
PRESENT_ROT_DAMPING = 0.002

#: Display colours (no effect on the physics): index, middle and thumb stand out in snapshots.
SKIN_RGBA = "0.86 0.72 0.62 1"
FINGER_RGBA: dict[str, str] = {
    "index": "0.35 0.7 0.35 1",
    "middle": "0.95 0.55 0.15 1",
    "thumb": "0.6 0.4 0.8 1",
}

ObjectKind = Literal["slot", "cylinder", "block", "sphere"]


@dataclass(frozen=True)
class FingerGeometry:
    """A long finger: knuckle position in the palm frame (m), phalanx lengths (3,) (m), radius (m)."""

    base: tuple[float, float, float]
    lengths: tuple[float, float, float]
    radius: float


@dataclass(frozen=True)
class ThumbGeometry:
    """The thumb: root in the palm frame, opposition axis, rest direction, segment lengths (3,).

    ``rest_yaw_deg`` is the metacarpal's direction in the palm plane at zero angles, measured
    from ``+x`` toward ``+y``; ``rest_pitch_deg`` tilts it toward ``+z``; ``rest_roll_deg`` turns
    the flexion axes about the metacarpal (0: at zero angles the thumb flexes toward ``+z``).
    ``ab_axis`` is the axis of ``THUMB_CMC_AB_AD`` in the palm frame (normalised by MuJoCo).
    The defaults were chosen (by least squares on fingertip positions) so that the closed posture
    of the MiniVIE "Tip Grasp" table brings the thumb and index pads together (tip centres 17 mm
    apart) and its open posture keeps the thumb near the palm plane.
    """

    root: tuple[float, float, float] = (0.040, 0.030, 0.0)
    ab_axis: tuple[float, float, float] = (0.245, -0.829, 0.5)
    rest_yaw_deg: float = 90.0
    rest_pitch_deg: float = -21.5
    rest_roll_deg: float = 64.5
    lengths: tuple[float, float, float] = (0.045, 0.033, 0.027)
    radius: float = 0.010


def _default_fingers() -> dict[str, FingerGeometry]:
    return {
        "index": FingerGeometry((0.030, 0.095, -0.004), (0.045, 0.025, 0.020), 0.009),
        "middle": FingerGeometry((0.010, 0.097, -0.004), (0.050, 0.030, 0.022), 0.009),
        "ring": FingerGeometry((-0.010, 0.094, -0.004), (0.047, 0.028, 0.021), 0.0085),
        "little": FingerGeometry((-0.030, 0.087, -0.004), (0.037, 0.020, 0.018), 0.0075),
    }


@dataclass(frozen=True)
class HandParams:
    """Everything the generated model depends on (SI units, angles in radians unless named _deg).

    ``servo_tau`` sets each actuator's velocity gain ``kv = kp * servo_tau``; ``armature`` is the
    reflected rotor inertia per joint (kg m^2). ``palm_pos`` / ``palm_euler_deg`` pose the palm in
    the world (extrinsic x-y-z Euler angles); gravity is ``-z`` in the world.
    """

    palm_half: tuple[float, float, float] = (0.0425, 0.0475, 0.0125)
    fingers: dict[str, FingerGeometry] = field(default_factory=_default_fingers)
    thumb: ThumbGeometry = field(default_factory=ThumbGeometry)
    kp: tuple[float, ...] = DEFAULT_KP
    force_limit: tuple[float, ...] = DEFAULT_FORCE_LIMIT
    servo_tau: float = 0.05
    armature: float = 1e-4
    joint_damping: float = 0.002
    density: float = 1000.0
    friction: float = 1.0
    timestep: float = 0.002
    palm_pos: tuple[float, float, float] = (0.0, 0.0, 0.3)
    palm_euler_deg: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        n = len(MPL_HAND_JOINT_NAMES)
        if len(self.kp) != n or len(self.force_limit) != n:
            raise ValueError(
                f"kp, force_limit: need {n} entries each, got {len(self.kp)}, {len(self.force_limit)}"
            )
        if min(self.kp) <= 0 or min(self.force_limit) <= 0:
            raise ValueError("kp, force_limit: every entry must be positive")
        if self.timestep <= 0 or self.servo_tau <= 0 or self.armature < 0:
            raise ValueError("timestep and servo_tau must be positive, armature >= 0")
        if set(self.fingers) != set(FINGERS[:4]):
            raise ValueError(f"fingers: need exactly {FINGERS[:4]}, got {tuple(self.fingers)}")


@dataclass(frozen=True)
class ObjectSpec:
    """An object, posed in the palm frame (m, extrinsic x-y-z Euler degrees).

    ``size``: sphere ``(r,)``; cylinder ``(r, half_length)`` (axis along its local z);
    block ``(hx, hy, hz)`` half-sizes; slot ``(hx, hy, hz, step_height, step_x)``: a block whose
    part with local ``x < step_x`` is raised by ``step_height`` on its ``+z`` face, so a finger
    over the raised part stops earlier than one over the lower part. ``fixed`` objects are
    welded to the world (a mounted object); others are free bodies of mass ``mass`` (kg).
    A ``presented`` free object is held out to the hand: weightless (gravity compensated) and
    on stiff springs (:data:`PRESENT_STIFFNESS`) to its pose, free to turn, until the plant lets
    it go (:meth:`sshc.sim.plant.MujocoHand.let_go`).
    """

    kind: ObjectKind
    pos: tuple[float, float, float]
    size: tuple[float, ...]
    mass: float = 0.1
    friction: float = 1.0
    fixed: bool = False
    euler_deg: tuple[float, float, float] = (0.0, 0.0, 0.0)
    name: str = "object"
    presented: bool = False

    def __post_init__(self) -> None:
        expected = {"sphere": 1, "cylinder": 2, "block": 3, "slot": 5}
        if self.kind not in expected:
            raise ValueError(f"kind: expected one of {sorted(expected)}, got {self.kind!r}")
        if len(self.size) != expected[self.kind]:
            raise ValueError(f"size: a {self.kind} needs {expected[self.kind]} numbers, got {len(self.size)}")
        if min(self.size[: min(3, len(self.size))]) <= 0 or self.mass <= 0 or self.friction <= 0:
            raise ValueError("size, mass and friction must be positive")


def slot_object(
    *,
    pos: tuple[float, float, float] = (0.0195, 0.104, 0.048),
    size: tuple[float, float, float, float, float] = (0.0175, 0.0115, 0.019, 0.006, 0.0),
    fixed: bool = True,
    mass: float = 0.05,
    friction: float = 1.0,
) -> ObjectSpec:
    """The slot object of the paper's Fig. 1, sized and placed for the default hand.

    By default a 35 x 23 x 38 mm block (centre 48 mm above the palm, just beyond the knuckles,
    over the index and middle fingers) with a 6 mm step on the ulnar (``-x``) half of its top,
    under the middle finger. Along the path ``p = (x, 1/3)`` of
    :func:`~sshc.sim.synergies.mpl_pinch_synergy` ("Power Grasp" and "Middle" superposed at full
    weight; kinematically, no servo error) the middle finger meets the step at about 20 % of ``x``, the
    index the lower part at about 54 % and the thumb the radial face at about 73 %: index and
    thumb close further than the middle finger. Mounted (``fixed``) by default. The defaults
    came from a random search over box and step sizes for those contact orders.
    """
    return ObjectSpec(
        "slot",
        pos=pos,
        size=size,
        mass=mass,
        friction=friction,
        fixed=fixed,
        name="slot",
    )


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
