"""A MuJoCo hand as a plant: 20 ms control period, physics substeps inside.

:class:`MujocoHand` is the MPL-like hand (:mod:`sshc.sim.mpl_model`); subclasses wrap other
models (:class:`sshc.sim.shadow.ShadowHand`) with the same controls and measurements. Per control
period the command ``(N,)`` (radians, in the plant's joint order) becomes the position
actuators' set-points (clipped to their control ranges), the physics runs ``substeps`` steps,
and the joint angles are read. The feedback is that reading plus
Gaussian noise (sd ``noise_sd``, drawn from the plant's seeded Generator), delayed so that the
feedback read at sample k shows the hand at sample ``k - feedback_delay`` (``feedback_delay >= 1``,
the convention of :class:`sshc.plants.kinematic.KinematicHand`).

Scenario controls: :meth:`MujocoHand.hold` pins joints at given angles with soft equality
constraints (a strong spring, stable at any stiffness since the solver treats it implicitly)
until :meth:`MujocoHand.release`; :meth:`MujocoHand.apply_torque` adds an external joint torque
for a number of control periods, :meth:`MujocoHand.apply_force` a force on any body (an object,
a phalanx); :meth:`MujocoHand.let_go` drops a presented object (see
:class:`~sshc.sim.mpl_model.ObjectSpec`); :meth:`MujocoHand.set_object` re-places the first
object. Measurements: contact force per finger and palm, servo torques, object state.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike

from sshc._validate import FloatArray, as_nonnegative_int, as_positive, as_vector
from sshc.sim.mpl_model import FINGERS, HandParams, ObjectSpec, mpl_hand_xml, palm_to_world
from sshc.synergy.mpl import MPL_HAND_JOINT_NAMES

if TYPE_CHECKING:
    import mujoco

__all__ = ["HOLD_TIMECONST", "PARTS", "MujocoHand"]

#: Hand parts whose contacts are reported, in this order.
PARTS: tuple[str, ...] = (*FINGERS, "palm")

#: Time constant (s) of the soft equality constraint that holds a joint (:meth:`MujocoHand.hold`).
HOLD_TIMECONST = 0.01


def _joints_of(m: mujoco.MjModel, body: int) -> range:
    return range(int(m.body_jntadr[body]), int(m.body_jntadr[body] + m.body_jntnum[body]))


def _finger_of(body_name: str) -> str | None:
    head = body_name.split("_")[0]
    return head if head in FINGERS or head == "palm" else None


class MujocoHand:
    """The MPL-like hand (:mod:`sshc.sim.mpl_model`) behind the plant contract.

    Parameters
    ----------
    params : HandParams, optional
        Geometry, servos and physics timestep of the hand.
    objects : sequence of ObjectSpec
        Objects in the scene (palm frame).
    noise_sd : float
        Feedback noise standard deviation, rad.
    feedback_delay : int
        ``d_f >= 1``, samples.
    dt : float
        Control period, s; must be a whole number of physics timesteps.
    open_posture : array_like, shape (20,), optional
        Posture at reset when ``reset`` is given none; default all zeros clipped to the limits.
    """

    def __init__(
        self,
        params: HandParams | None = None,
        objects: Sequence[ObjectSpec] = (),
        *,
        noise_sd: float = 0.0,
        feedback_delay: int = 1,
        dt: float = 0.02,
        open_posture: ArrayLike | None = None,
    ) -> None:
        import mujoco

        self.params = HandParams() if params is None else params
        self.objects = tuple(objects)
        spec = mujoco.MjSpec.from_string(mpl_hand_xml(self.params, self.objects))
        self._setup(
            spec,
            MPL_HAND_JOINT_NAMES,
            noise_sd=noise_sd,
            feedback_delay=feedback_delay,
            dt=dt,
            open_posture=open_posture,
        )

    def _setup(
        self,
        spec: mujoco.MjSpec,
        joint_names: Sequence[str],
        *,
        noise_sd: float,
        feedback_delay: int,
        dt: float,
        open_posture: ArrayLike | None,
    ) -> None:
        """Compile ``spec`` with hold constraints on ``joint_names`` (one actuator each) and set up."""
        import mujoco

        self._mj = mujoco
        self.joint_names = tuple(joint_names)
        self.n_joints = len(self.joint_names)
        self.model: mujoco.MjModel = self._compile(spec)
        self.data: mujoco.MjData = mujoco.MjData(self.model)
        self._eq_ids = np.array([self.model.equality(f"hold_{n}").id for n in self.joint_names])
        self.dt = as_positive("dt", dt)
        ratio = self.dt / self.model.opt.timestep
        self.substeps = round(ratio)
        if self.substeps < 1 or abs(ratio - self.substeps) > 1e-9:
            raise ValueError(f"dt: {dt} s is not a whole number of {self.model.opt.timestep} s timesteps")
        self.noise_sd = float(noise_sd)
        if not np.isfinite(self.noise_sd) or self.noise_sd < 0:
            raise ValueError(f"noise_sd: must be finite and >= 0, got {noise_sd!r}")
        self.feedback_delay = as_nonnegative_int("feedback_delay", feedback_delay)
        if self.feedback_delay < 1:
            raise ValueError("feedback_delay: must be >= 1 (the loop itself takes one sample)")
        m = self.model
        self._jids = np.array([m.joint(j).id for j in self.joint_names])
        self._qadr = m.jnt_qposadr[self._jids].copy()
        self._dadr = m.jnt_dofadr[self._jids].copy()
        self._act = np.array([int(np.flatnonzero(m.actuator_trnid[:, 0] == j)[0]) for j in self._jids])
        self._lower = m.actuator_ctrlrange[self._act, 0].copy()
        self._upper = m.actuator_ctrlrange[self._act, 1].copy()
        default_open = np.clip(np.zeros(self.n_joints), self._lower, self._upper)
        self.open_posture = (
            default_open if open_posture is None else as_vector("open_posture", open_posture, self.n_joints)
        )
        self._geom_finger = [self._part_of(m.body(m.geom_bodyid[g]).name) for g in range(m.ngeom)]
        object_bodies = {m.body(o.name).id for o in self.objects}
        self._geom_object = np.array([m.geom_bodyid[g] in object_bodies for g in range(m.ngeom)])
        self._presented = [m.body(o.name).id for o in self.objects if o.presented and not o.fixed]
        self._presented_joints = np.array(
            [j for b in self._presented for j in _joints_of(m, b)],
            dtype=np.int64,
        )
        self._presented_dofs = np.array(
            [m.body_dofadr[b] + i for b in self._presented for i in range(6)], dtype=np.int64
        )
        self._presented_stiffness = m.jnt_stiffness[self._presented_joints].copy()
        self._presented_damping = m.dof_damping[self._presented_dofs].copy()
        self._torque: FloatArray = np.zeros(self.n_joints)
        self._torque_steps = 0
        self._force_body = -1
        self._force: FloatArray = np.zeros(3)
        self._force_steps = 0
        self._rng = np.random.default_rng(0)
        self.reset(seed=0)

    @staticmethod
    def _part_of(body_name: str) -> str | None:
        """The hand part (:data:`~sshc.sim.mpl_model.FINGERS` or ``"palm"``) a body belongs to."""
        return _finger_of(body_name)

    def _to_world(self, point: FloatArray, euler_deg: Sequence[float]) -> tuple[FloatArray, FloatArray]:
        """World pose of a pose in the palm frame."""
        return palm_to_world(self.params, point, euler_deg)

    def _compile(self, spec: mujoco.MjSpec) -> mujoco.MjModel:
        """``spec`` plus one inactive joint-equality constraint per joint (for holds).

        A joint equality with one joint pins it at ``eq_data[0]`` (hinge reference angle 0).
        """
        mj = self._mj
        for name in self.joint_names:
            eq = spec.add_equality()
            eq.type = mj.mjtEq.mjEQ_JOINT
            eq.name1 = name
            eq.name = f"hold_{name}"
            eq.active = False
            eq.solref = [HOLD_TIMECONST, 1.0]
        return spec.compile()

    # -- plant contract ------------------------------------------------------------------
    def reset(
        self, *, seed: int | np.random.Generator | None = None, posture: ArrayLike | None = None
    ) -> FloatArray:
        """Start at rest at ``posture`` (default the open posture), objects at their model poses."""
        if seed is not None:
            self._rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
        start = self.open_posture if posture is None else as_vector("posture", posture, self.n_joints)
        start = np.clip(start, self._lower, self._upper)
        mj, m, d = self._mj, self.model, self.data
        mj.mj_resetData(m, d)
        d.qpos[self._qadr] = start
        d.ctrl[self._act] = start
        self.release()
        self._torque[:] = 0.0
        self._torque_steps = 0
        self._force_steps = 0
        for body in self._presented:
            m.body_gravcomp[body] = 1.0
        m.jnt_stiffness[self._presented_joints] = self._presented_stiffness
        m.dof_damping[self._presented_dofs] = self._presented_damping
        mj.mj_forward(m, d)
        self._readings: deque[FloatArray] = deque(maxlen=self.feedback_delay)
        for _ in range(self.feedback_delay):
            self._readings.append(self._sense())
        return self._readings[0].copy()

    def _sense(self) -> FloatArray:
        angles = np.array(self.data.qpos[self._qadr], dtype=np.float64)
        if self.noise_sd == 0.0:
            return angles
        return angles + self._rng.normal(0.0, self.noise_sd, self.n_joints)

    @property
    def actual(self) -> FloatArray:
        """True joint angles now, shape ``(20,)``, rad."""
        return np.array(self.data.qpos[self._qadr], dtype=np.float64)

    def step(self, command: ArrayLike) -> FloatArray:
        """Servo to ``command`` ``(20,)`` for one control period; return the next feedback ``(20,)``."""
        cmd = as_vector("command", command, self.n_joints)
        d = self.data
        d.ctrl[self._act] = np.clip(cmd, self._lower, self._upper)
        d.qfrc_applied[self._dadr] = self._torque if self._torque_steps > 0 else 0.0
        if self._force_body >= 0:
            d.xfrc_applied[self._force_body, :3] = self._force if self._force_steps > 0 else 0.0
        self._mj.mj_step(self.model, d, nstep=self.substeps)
        # mj_step evaluates sensors, contacts and actuator forces before its last integration;
        # one forward pass makes all of them describe the state now.
        self._mj.mj_forward(self.model, d)
        if self._torque_steps > 0:
            self._torque_steps -= 1
        if self._force_steps > 0:
            self._force_steps -= 1
        self._readings.append(self._sense())
        return self._readings[0].copy()

    # -- scenario controls ---------------------------------------------------------------
    def set_object(self, placement: ArrayLike | None) -> None:
        """Re-place the first object at ``placement`` ``(3,)`` (palm frame, m); ``None`` leaves it.

        A free object gets the new position at rest; a fixed one has its body moved; both stay
        there across :meth:`reset`. The
        kinematic hands' per-joint contact arrays have no meaning here and are refused.
        """
        if placement is None:
            return
        if not self.objects:
            raise ValueError("set_object: the scene has no object to place")
        pos = as_vector("placement", placement, 3)
        world, quat = self._to_world(pos, self.objects[0].euler_deg)
        m, d = self.model, self.data
        body = m.body(self.objects[0].name)
        if self.objects[0].fixed or self.objects[0].presented:
            m.body_pos[body.id] = world
        else:
            adr = m.jnt_qposadr[body.jntadr[0]]
            m.qpos0[adr : adr + 3] = world  # so that reset() starts it there too
            m.qpos0[adr + 3 : adr + 7] = quat
            d.qpos[adr : adr + 7] = m.qpos0[adr : adr + 7]
            d.qvel[m.jnt_dofadr[body.jntadr[0]] : m.jnt_dofadr[body.jntadr[0]] + 6] = 0.0
        self._mj.mj_forward(m, d)

    def hold(self, joints: Sequence[int], positions: ArrayLike) -> None:
        """Pin ``joints`` at ``positions`` (rad) by soft constraints until :meth:`release`."""
        pos = as_vector("positions", positions, len(joints))
        for j, value in zip(joints, pos, strict=True):
            if not 0 <= j < self.n_joints:
                raise ValueError(f"joints: index {j} outside 0..{self.n_joints - 1}")
            eq = self._eq_ids[j]
            self.model.eq_data[eq, :5] = (value, 0.0, 0.0, 0.0, 0.0)
            self.data.eq_active[eq] = 1

    def release(self) -> None:
        """Let every held joint follow its servo again."""
        self.data.eq_active[self._eq_ids] = 0

    def apply_torque(self, torques: ArrayLike, n_steps: int) -> None:
        """Add the joint torques ``(20,)`` (N m) during the next ``n_steps`` control periods."""
        self._torque = as_vector("torques", torques, self.n_joints)
        self._torque_steps = as_nonnegative_int("n_steps", n_steps)

    def apply_force(self, body: str, force: ArrayLike, n_steps: int) -> None:
        """Push ``body`` (a body name, e.g. an object or a phalanx) with ``force`` ``(3,)`` (N, world
        frame) at its centre of mass during the next ``n_steps`` control periods.

        One pushed body at a time; a new call replaces the previous push.
        """
        if self._force_body >= 0:
            self.data.xfrc_applied[self._force_body, :] = 0.0
        self._force_body = int(self.model.body(body).id)
        self._force = as_vector("force", force, 3)
        self._force_steps = as_nonnegative_int("n_steps", n_steps)

    def let_go(self) -> None:
        """Give every presented object its weight (see :class:`~sshc.sim.mpl_model.ObjectSpec`)."""
        for body in self._presented:
            self.model.body_gravcomp[body] = 0.0
        self.model.jnt_stiffness[self._presented_joints] = 0.0
        self.model.dof_damping[self._presented_dofs] = 0.0

    def finger_bodies(self, finger: str) -> tuple[str, ...]:
        """Names of the bodies of hand part ``finger``, from the palm outward."""
        m = self.model
        return tuple(m.body(b).name for b in range(m.nbody) if self._part_of(m.body(b).name) == finger)

    # -- measurements --------------------------------------------------------------------
    @property
    def time(self) -> float:
        """Simulated time since reset, s."""
        return float(self.data.time)

    @property
    def actuator_forces(self) -> FloatArray:
        """Servo torques now, shape ``(N,)``, N m (within the force limits), in joint order."""
        return np.array(self.data.actuator_force[self._act], dtype=np.float64)

    def contact_forces(self) -> dict[str, float]:
        """Total normal contact force (N) between each hand part and any object.

        Keys are ``"index"``, ``"middle"``, ``"ring"``, ``"little"``, ``"thumb"``, ``"palm"``;
        a part touching nothing has 0.
        """
        out = dict.fromkeys(PARTS, 0.0)
        m, d = self.model, self.data
        wrench = np.zeros(6)
        for i in range(d.ncon):
            con = d.contact[i]
            g1, g2 = int(con.geom1), int(con.geom2)
            for hand, other in ((g1, g2), (g2, g1)):
                part = self._geom_finger[hand]
                if part is not None and self._geom_object[other]:
                    self._mj.mj_contactForce(m, d, i, wrench)
                    out[part] += float(abs(wrench[0]))
        return out

    def contacts(self, threshold: float = 1e-3) -> dict[str, bool]:
        """Which hand parts touch an object with more than ``threshold`` N of normal force."""
        return {k: v > threshold for k, v in self.contact_forces().items()}

    def object_state(self, index: int = 0) -> dict[str, FloatArray]:
        """Object ``index``'s world ``position`` (3,), ``quat`` (4,, w x y z), ``velocity`` (3,) and
        ``angular_velocity`` (3,) (both in the world frame)."""
        if not 0 <= index < len(self.objects):
            raise ValueError(f"index: the scene has {len(self.objects)} object(s)")
        m, d = self.model, self.data
        body = m.body(self.objects[index].name).id
        vel = np.zeros(6)
        self._mj.mj_objectVelocity(m, d, self._mj.mjtObj.mjOBJ_BODY, body, vel, 0)
        return {
            "position": np.array(d.xpos[body], dtype=np.float64),
            "quat": np.array(d.xquat[body], dtype=np.float64),
            "velocity": vel[3:].copy(),
            "angular_velocity": vel[:3].copy(),
        }

    def object_position(self, index: int = 0) -> FloatArray:
        """World position ``(3,)`` of object ``index``, m."""
        if not 0 <= index < len(self.objects):
            raise ValueError(f"index: the scene has {len(self.objects)} object(s)")
        return np.array(self.data.body(self.objects[index].name).xpos, dtype=np.float64)
