"""The virtual MPL (vMPL) wire format of MiniVIE, both directions, as pure functions.

* Joint command (controller -> limb, UDP port 25000 right / 25100 left): 27 little-endian float32
  angles in radians, the 7 arm joints then the 20 hand joints (108 bytes).
* Percepts (limb -> controller, port 25001 right / 25101 left): 27 joints x (angle, velocity,
  torque) float32 little-endian, interleaved per joint (324 bytes); optionally followed by 37
  uint16 contact values (398 bytes), then 15 or 70 float32 fingertip sensor values (458 or 678).

Decoders raise :class:`~sshc.runtime.udp.DecodeError` (a ``ValueError``) with a drop reason.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike

from sshc._validate import FloatArray
from sshc.runtime.udp import DecodeError
from sshc.synergy.mpl import MPL_HAND_JOINT_NAMES, MPL_HAND_LIMITS_RAD, MPL_N_ARM_JOINTS, MPL_N_HAND_JOINTS

__all__ = [
    "ARM_JOINT_NAMES",
    "ARM_LIMITS_DEG",
    "COMMAND_BYTES",
    "N_MPL_JOINTS",
    "PERCEPT_BYTES",
    "PORTS",
    "Percepts",
    "decode_command",
    "decode_percepts",
    "encode_command",
    "encode_percepts",
    "mpl_limits_rad",
]

N_MPL_JOINTS = MPL_N_ARM_JOINTS + MPL_N_HAND_JOINTS
#: The arm joints in MiniVIE order and their default user limits in degrees.
ARM_JOINT_NAMES: tuple[str, ...] = (
    "SHOULDER_FE",
    "SHOULDER_AB_AD",
    "HUMERAL_ROT",
    "ELBOW",
    "WRIST_ROT",
    "WRIST_AB_AD",
    "WRIST_FE",
)
ARM_LIMITS_DEG: tuple[tuple[float, float], ...] = (
    (-35.0, 170.0),
    (-90.0, 0.0),
    (-35.0, 80.0),
    (0.0, 130.0),
    (-85.0, 85.0),
    (-45.0, 45.0),
    (-60.0, 60.0),
)
JOINT_NAMES: tuple[str, ...] = ARM_JOINT_NAMES + MPL_HAND_JOINT_NAMES
COMMAND_BYTES = 4 * N_MPL_JOINTS
_BASE = 3 * 4 * N_MPL_JOINTS
N_CONTACTS = 37
#: Accepted percept sizes: joints only; + contacts; + contacts and 15 or 70 fingertip values.
PERCEPT_BYTES: tuple[int, ...] = (
    _BASE,
    _BASE + 2 * N_CONTACTS,
    _BASE + 2 * N_CONTACTS + 60,
    _BASE + 2 * N_CONTACTS + 280,
)
#: (command port, percept port) of each arm.
PORTS: dict[str, tuple[int, int]] = {"right": (25000, 25001), "left": (25100, 25101)}

_F32 = np.dtype("<f4")
_U16 = np.dtype("<u2")


def mpl_limits_rad() -> tuple[FloatArray, FloatArray]:
    """Lower and upper limits of all 27 joints, radians, each ``(27,)``."""
    arm = np.deg2rad(np.array(ARM_LIMITS_DEG))
    hand = np.array(MPL_HAND_LIMITS_RAD)
    both = np.vstack([arm, hand])
    return both[:, 0].copy(), both[:, 1].copy()


def encode_command(angles: ArrayLike) -> bytes:
    """The 108-byte command of 27 angles (rad); ``ValueError`` unless finite, float32-sized, (27,)."""
    q = np.asarray(angles, dtype=np.float64)
    if q.shape != (N_MPL_JOINTS,):
        raise ValueError(f"angles: expected shape ({N_MPL_JOINTS},), got {q.shape}")
    if not float(np.abs(q).max()) <= 1e6:  # false for NaN too
        raise ValueError("angles: every angle must be finite and below 1e6 rad")
    return q.astype(_F32).tobytes()


def decode_command(data: bytes | memoryview) -> FloatArray:
    """The 27 angles ``(27,)`` of a command datagram; DecodeError ``size`` or ``nonfinite``."""
    if len(data) != COMMAND_BYTES:
        raise DecodeError("size", f"command: {len(data)} bytes, expected {COMMAND_BYTES}")
    with np.errstate(invalid="ignore"):  # a signalling NaN warns on the cast
        q = np.frombuffer(data, dtype=_F32).astype(np.float64)
    if not np.all(np.isfinite(q)):
        raise DecodeError("nonfinite", "command: non-finite angle")
    return q


class Percepts(NamedTuple):
    """One percept datagram: ``angles``, ``velocity``, ``torque`` each ``(27,)``; ``contacts``
    ``(37,)`` and ``fingertips`` ``(15,)`` or ``(70,)`` when sent."""

    angles: FloatArray
    velocity: FloatArray
    torque: FloatArray
    contacts: FloatArray | None = None
    fingertips: FloatArray | None = None


def encode_percepts(
    angles: ArrayLike,
    velocity: ArrayLike | None = None,
    torque: ArrayLike | None = None,
    contacts: ArrayLike | None = None,
    fingertips: ArrayLike | None = None,
) -> bytes:
    """The percept datagram; velocity and torque default to zeros; fingertips need contacts."""
    a = np.asarray(angles, dtype=np.float64)
    v = np.zeros(N_MPL_JOINTS) if velocity is None else np.asarray(velocity, dtype=np.float64)
    t = np.zeros(N_MPL_JOINTS) if torque is None else np.asarray(torque, dtype=np.float64)
    for name, x in (("angles", a), ("velocity", v), ("torque", t)):
        if x.shape != (N_MPL_JOINTS,):
            raise ValueError(f"{name}: expected shape ({N_MPL_JOINTS},), got {x.shape}")
    parts = [np.stack([a, v, t], axis=1).astype(_F32).tobytes()]
    if contacts is not None:
        c = np.asarray(contacts)
        if c.shape != (N_CONTACTS,) or np.any(c < 0) or np.any(c > 65535):
            raise ValueError(f"contacts: expected {N_CONTACTS} values in 0..65535")
        parts.append(c.astype(_U16).tobytes())
    if fingertips is not None:
        if contacts is None:
            raise ValueError("fingertips: need contacts before them")
        f = np.asarray(fingertips, dtype=np.float64)
        if f.shape not in ((15,), (70,)):
            raise ValueError(f"fingertips: expected 15 or 70 values, got shape {f.shape}")
        parts.append(f.astype(_F32).tobytes())
    return b"".join(parts)


def decode_percepts(data: bytes | memoryview) -> Percepts:
    """Decode a percept datagram of one of :data:`PERCEPT_BYTES`; DecodeError ``size`` otherwise.

    Non-finite numbers are kept as NaN (that joint's reading is missing) rather than dropping the
    whole datagram; the controller leaves missing joints out of its update.
    """
    n = len(data)
    if n not in PERCEPT_BYTES:
        raise DecodeError("size", f"percepts: {n} bytes, expected one of {PERCEPT_BYTES}")
    with np.errstate(invalid="ignore"):  # a signalling NaN warns on the cast
        joints = np.frombuffer(data, dtype=_F32, count=3 * N_MPL_JOINTS).astype(np.float64)
        finite = np.isfinite(joints)
        if not finite.all():
            joints[~finite] = math.nan
        joints = joints.reshape(N_MPL_JOINTS, 3)
        contacts = fingertips = None
        if n > _BASE:
            contacts = np.frombuffer(data, dtype=_U16, count=N_CONTACTS, offset=_BASE).astype(np.float64)
        if n > _BASE + 2 * N_CONTACTS:
            extra = (n - _BASE - 2 * N_CONTACTS) // 4
            tips = np.frombuffer(data, dtype=_F32, count=extra, offset=_BASE + 2 * N_CONTACTS)
            fingertips = tips.astype(np.float64)
            fingertips[~np.isfinite(fingertips)] = math.nan
    angles, velocity, torque = joints.T.copy()  # each (27,), contiguous
    return Percepts(angles, velocity, torque, contacts, fingertips)
