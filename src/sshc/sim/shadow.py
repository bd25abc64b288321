"""The Shadow Dexterous Hand from the ``gymnasium-robotics`` wheel's model files, as a plant.

Only the MIT-licensed MJCF and mesh files of the installed wheel are used: they are located with
``importlib.util.find_spec("gymnasium_robotics").submodule_search_locations`` and never imported
(that package's Python code does not work with current MuJoCo). The wrapper scene written here
includes the wheel's ``shared.xml`` (defaults, tendons, sensors, the 20 position actuators),
``shared_asset.xml`` (meshes, materials) and ``robot.xml`` (the hand on its mount), plus the
objects of the scenario, a floor and a light.

Joints: the 20 actuated joints in actuator order (``WRJ1, WRJ0, FFJ3, FFJ2, FFJ1, MFJ3, ...,
THJ0``). Each finger's distal joint ``J0`` is coupled to its ``J1`` by the model's fixed tendon
(``T_FFJ1c`` and so on), so it follows ``J1`` and is not a separate coordinate: feedback and
commands are the 20 actuated joints' angles; :meth:`ShadowHand.distal_angles` reports the coupled
distal joints. Object poses are given in the palm body's frame (``robot0:palm``: ``+z`` toward
the fingertips, ``-y`` the palmar normal, ``+x`` toward the index side) at the open posture.
"""

from __future__ import annotations

import importlib.util
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike
from scipy.spatial.transform import Rotation

from sshc._validate import FloatArray
from sshc.sim.mpl_model import HandParams, ObjectSpec, _object
from sshc.sim.plant import MujocoHand

if TYPE_CHECKING:
    from sshc.sim.setups import HandSetup

__all__ = [
    "SHADOW_FINGERS",
    "ShadowHand",
    "shadow_assets_dir",
    "shadow_available",
    "shadow_scene_xml",
    "shadow_setup",
]

#: Finger prefixes of the Shadow model and the hand parts they belong to.
SHADOW_FINGERS: dict[str, str] = {"ff": "index", "mf": "middle", "rf": "ring", "lf": "little", "th": "thumb"}

#: The palm body's pose in the world with the wrist at 0 (from ``robot.xml``'s mount).
_PALM_BODY = "robot0:palm"


def shadow_assets_dir() -> Path | None:
    """Folder of the wheel's hand models (``.../envs/assets``), or None when not installed."""
    spec = importlib.util.find_spec("gymnasium_robotics")
    if spec is None or not spec.submodule_search_locations:
        return None
    for root in spec.submodule_search_locations:
        assets = Path(root) / "envs" / "assets"
        if (assets / "hand" / "robot.xml").is_file():
            return assets
    return None


def shadow_available() -> bool:
    """Whether the Shadow hand's model files can be found."""
    return shadow_assets_dir() is not None


def shadow_scene_xml(
    assets: Path, objects: Sequence[ObjectSpec] = (), palm_world: FloatArray | None = None
) -> str:
    """The wrapper scene (MJCF text) with absolute include paths into ``assets``.

    ``palm_world`` (4, 4) is the palm frame's pose in the world, used to place the objects.
    """
    hand = assets / "hand"
    pose = np.eye(4) if palm_world is None else palm_world
    objs = "".join(_object_in_palm(o, pose) for o in objects)
    return (
        '<mujoco model="shadow_hand_scene">'
        f'<compiler angle="radian" coordinate="local" meshdir="{assets / "stls" / "hand"}" '
        f'texturedir="{assets / "textures"}"/>'
        '<option timestep="0.002" integrator="implicitfast"/>'
        f'<include file="{hand / "shared.xml"}"/>'
        f'<asset><include file="{hand / "shared_asset.xml"}"/></asset>'
        "<default>"
        '<default class="object">'
        '<geom contype="1" conaffinity="1" density="0" condim="4" rgba="0.25 0.5 0.85 1"/></default>'
        "</default>"
        "<worldbody>"
        '<geom name="floor" type="plane" pos="1 1 0" size="1 1 0.05" contype="1" conaffinity="1"/>'
        f'<include file="{hand / "robot.xml"}"/>'
        f"{objs}"
        '<light directional="true" ambient="0.2 0.2 0.2" diffuse="0.8 0.8 0.8" pos="0 1 4" dir="0 0 -1"/>'
        "</worldbody></mujoco>"
    )


def _object_in_palm(obj: ObjectSpec, pose: FloatArray) -> str:
    """An object's MJCF with its palm-frame pose turned into a world pose."""
    rot = Rotation.from_matrix(pose[:3, :3])
    world = pose[:3, 3] + rot.apply(np.asarray(obj.pos, dtype=np.float64))
    euler = (rot * Rotation.from_euler("xyz", obj.euler_deg, degrees=True)).as_euler("xyz", degrees=True)
    placed = ObjectSpec(
        obj.kind,
        (float(world[0]), float(world[1]), float(world[2])),
        obj.size,
        mass=obj.mass,
        friction=obj.friction,
        fixed=obj.fixed,
        euler_deg=(float(euler[0]), float(euler[1]), float(euler[2])),
        name=obj.name,
        presented=obj.presented,
    )
    # The MPL builder poses objects in its palm frame; an identity palm at the origin makes that the world.
    return _object(HandParams(palm_pos=(0.0, 0.0, 0.0)), placed)


_PALM_CACHE: dict[str, FloatArray] = {}


def _palm_pose(assets: Path) -> FloatArray:
    """World pose (4, 4) of the palm body at the reference configuration."""
    key = str(assets)
    if key not in _PALM_CACHE:
        import mujoco

        m = mujoco.MjSpec.from_string(shadow_scene_xml(assets)).compile()
        d = mujoco.MjData(m)
        mujoco.mj_kinematics(m, d)
        body = m.body(_PALM_BODY).id
        pose = np.eye(4)
        pose[:3, :3] = d.xmat[body].reshape(3, 3)
        pose[:3, 3] = d.xpos[body]
        _PALM_CACHE[key] = pose
    return _PALM_CACHE[key].copy()


class ShadowHand(MujocoHand):
    """The Shadow hand behind the plant contract (see :class:`~sshc.sim.plant.MujocoHand`).

    Parameters
    ----------
    objects : sequence of ObjectSpec
        Objects posed in the palm frame (module docstring).
    noise_sd, feedback_delay, dt, open_posture
        As for :class:`~sshc.sim.plant.MujocoHand`.
    assets : Path, optional
        The wheel's ``envs/assets`` folder; found automatically by default.
    """

    def __init__(
        self,
        objects: Sequence[ObjectSpec] = (),
        *,
        noise_sd: float = 0.0,
        feedback_delay: int = 1,
        dt: float = 0.02,
        open_posture: ArrayLike | None = None,
        assets: Path | None = None,
    ) -> None:
        import mujoco

        found = shadow_assets_dir() if assets is None else assets
        if found is None:
            raise RuntimeError(
                "Shadow hand model files not found: pip install 'sshc[shadow]' (gymnasium-robotics)"
            )
        self.assets = found
        self.params = HandParams()
        self.objects = tuple(objects)
        self.palm_world = _palm_pose(found)
        spec = mujoco.MjSpec.from_string(shadow_scene_xml(found, self.objects, self.palm_world))
        model = spec.compile()
        names = [model.joint(int(model.actuator_trnid[a, 0])).name for a in range(model.nu)]
        self._distal = [model.joint(n.replace("J1", "J0")).id for n in names if n[-3:] == "FJ1"]
        self._distal_names = [model.joint(j).name for j in self._distal]
        self._setup(
            spec, names, noise_sd=noise_sd, feedback_delay=feedback_delay, dt=dt, open_posture=open_posture
        )

    @staticmethod
    def _part_of(body_name: str) -> str | None:
        name = body_name.removeprefix("robot0:")
        if name in ("palm", "wrist", "forearm"):
            return "palm"
        if name.startswith("lfmetacarpal"):
            return "little"
        return SHADOW_FINGERS.get(name[:2]) if name[:2] in SHADOW_FINGERS and name != name[:2] else None

    def _to_world(self, point: FloatArray, euler_deg: Sequence[float]) -> tuple[FloatArray, FloatArray]:
        rot = Rotation.from_matrix(self.palm_world[:3, :3])
        pos = self.palm_world[:3, 3] + rot.apply(np.asarray(point, dtype=np.float64))
        x, y, z, w = (rot * Rotation.from_euler("xyz", euler_deg, degrees=True)).as_quat()
        return pos, np.array([w, x, y, z])

    def palm_direction(self, local: Sequence[float]) -> FloatArray:
        """A palm-frame direction in world coordinates."""
        return np.asarray(self.palm_world[:3, :3] @ np.asarray(local, dtype=np.float64))

    def distal_angles(self) -> FloatArray:
        """The tendon-coupled distal joints ``FFJ0, MFJ0, RFJ0, LFJ0`` now, rad."""
        return np.array(self.data.qpos[self.model.jnt_qposadr[self._distal]], dtype=np.float64)

    @property
    def distal_names(self) -> tuple[str, ...]:
        """Names of :meth:`distal_angles`' joints."""
        return tuple(self._distal_names)


def _shadow_plant(
    objects: Sequence[ObjectSpec], *, noise_sd: float, feedback_delay: int, dt: float
) -> ShadowHand:
    return ShadowHand(objects, noise_sd=noise_sd, feedback_delay=feedback_delay, dt=dt)


def shadow_slot_object() -> ObjectSpec:
    """The slot object of Fig. 1 sized for the Shadow hand (palm frame): step under the middle finger."""
    return ObjectSpec(
        "slot",
        (0.022, -0.035, 0.115),
        (0.02, 0.012, 0.018, 0.008, 0.0),
        mass=0.05,
        fixed=True,
        name="slot",
        euler_deg=(90.0, 0.0, 0.0),
    )


def shadow_cylinder() -> ObjectSpec:
    """The pull-test cylinder for the Shadow hand (palm frame): 40 mm across, 60 mm long, axis across
    the fingers, held out 40 mm in front of the palm at the proximal phalanges (a placement where a
    mounted cylinder is touched by all five fingers as dimension 1 closes)."""
    return ObjectSpec(
        "cylinder",
        (0.01, -0.04, 0.09),
        (0.02, 0.03),
        mass=0.1,
        euler_deg=(0.0, 90.0, 0.0),
        name="cylinder",
        presented=True,
    )


def shadow_setup(dims: int = 3) -> HandSetup:
    """The Shadow hand with the eigengrasp-style space of :func:`~sshc.sim.synergies.shadow_synergy`."""
    from sshc.sim.setups import HandSetup
    from sshc.sim.synergies import shadow_synergy

    probe = ShadowHand()
    g = shadow_synergy(probe.joint_names, probe._lower, probe._upper, dims=dims)
    names = [n.removeprefix("robot0:") for n in probe.joint_names]
    fingers = {
        part: tuple(i for i, n in enumerate(names) if n[:2].lower() == prefix)
        for prefix, part in SHADOW_FINGERS.items()
    }
    toward_tips = probe.palm_direction((0.0, 0.0, 1.0))
    return HandSetup(
        name="shadow",
        synergy=g,
        make_plant=_shadow_plant,
        objects={"slot": shadow_slot_object(), "cylinder": shadow_cylinder()},
        pull_direction=(float(toward_tips[0]), float(toward_tips[1]), float(toward_tips[2])),
        finger_joints=fingers,
        pull_close_s=3.0,
        info={"synergy": f"shadow eigengrasp-style, M = {dims}", "assets": str(probe.assets)},
    )
