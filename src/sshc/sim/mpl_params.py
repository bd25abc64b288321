"""The MPL-like hand's description: geometry, servos, and the objects presented to it.

Frame of the palm (metres): ``+y`` runs from the wrist to the knuckles, ``+z`` is the palmar
normal (the palm faces ``+z``), ``+x`` points to the thumb side; the palmar surface is ``z = 0``,
the wrist edge ``y = 0``. Finger flexion is a positive rotation about the finger's ``+x`` axis;
a positive abduction angle turns a finger toward ``-x``. :mod:`sshc.sim.mpl_model` turns a
description into an MJCF model.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

from sshc.synergy.mpl import MPL_HAND_JOINT_NAMES

__all__ = [
    "DEFAULT_FORCE_LIMIT",
    "DEFAULT_KP",
    "FINGERS",
    "FINGER_RGBA",
    "PRESENT_DAMPING",
    "PRESENT_ROT_DAMPING",
    "PRESENT_STIFFNESS",
    "SKIN_RGBA",
    "FingerGeometry",
    "HandParams",
    "ObjectKind",
    "ObjectSpec",
    "ThumbGeometry",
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
