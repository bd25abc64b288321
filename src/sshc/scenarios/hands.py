"""The paper's scenarios adapted to 20-joint hands (MPL with ROC spaces, human hand with eigengrasps).

A :class:`HandTask` fixes a synergy map and the control-space points the scenarios use: the open
hand, the closed end of the grasp path (``closing path`` ``p(s) = open + s (closed - open)``,
``s`` in [0, 1]) and the posture of the push and hold scenarios. The object of the grasp scenario
stops the ``stopped_joints`` (by default the index and middle fingers' flexion joints) where the
path puts them at ``s = contact_fraction``; every other joint is free, so the hand must form to
the object. The release scenario's object is held in the whole hand: it stops every joint the path
moves, at ``s = release_fraction``. All angles in radians.

Metric names follow :mod:`sshc.scenarios.paper` where they apply (``hold_mismatch``,
``latency_s``, ``retained_fraction``, ``residual_fraction``, ``drift_rms``, ``jitter_rms``).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from sshc._validate import BoolArray, FloatArray
from sshc.plants.hands import DEFAULT_NOISE_SD, human20_hand, mpl_hand
from sshc.plants.kinematic import KinematicHand
from sshc.scenarios.metrics import first_time, rms, schedule, window, window_mean
from sshc.scenarios.pushes import push_scenario
from sshc.scenarios.simulate import Scenario, Trajectory
from sshc.synergy.base import SynergyMap
from sshc.synergy.limited import JointLimitedSynergy

__all__ = [
    "CLOSING_RATE",
    "GRASP_HOLD",
    "GRIP_RATE",
    "HAND_ADAPTIVE_Q_P_SCALE",
    "HAND_Q_P_SCALE",
    "PUSH_SIZE",
    "RELEASE_PATH_FRACTION",
    "HandKind",
    "HandTask",
    "along",
    "along_direction",
    "grasp",
    "grasp_metrics",
    "hold_noise",
    "hold_noise_metrics",
    "interior_normal",
    "joint_release_latency",
    "off",
    "release",
    "release_latency",
    "release_opening",
]

HandKind = Literal["mpl", "human20"]
DT = 0.02
#: ``q_p_scale`` of the SSHC on the 20-joint hands (relative to noise variance 0.3; see
#: :mod:`sshc.scenarios.evaluate`).
HAND_Q_P_SCALE = 3e-4
#: Nominal ``q_p_scale`` of the adaptive SSHC (:mod:`sshc.features.adaptive`) on the 20-joint hands.
HAND_ADAPTIVE_Q_P_SCALE = 1e-4
#: Closing speed along the path, path fractions per second (the whole path in 2 s).
CLOSING_RATE = 0.5
#: The light closing command kept up while holding, path fractions per second.
GRIP_RATE = 0.05
#: Grasp timeline, s: rest, close to ``grasp_end``, grip, and the hold window measured.
GRASP_START, GRASP_GRIP_END = 0.2, 5.0
GRASP_HOLD = (3.5, 5.0)
#: Size of the pushes along and off the manifold: joint-space norm, radians.
PUSH_SIZE = 0.2
#: Joints whose angle is within this of a limit are left out of the off-manifold push, radians.
LIMIT_MARGIN = 0.1
#: A stopped joint counts as released once it is this far off the object, radians.
RELEASE_DISTANCE = 0.05
#: The hand counts as released once it has opened this fraction of its closing path off the object:
#: on the paper's hand, 5 % of the path is the index finger's 0.05 of ``sshc.scenarios.paper``.
RELEASE_PATH_FRACTION = 0.05


@dataclass(frozen=True, eq=False)
class HandTask:
    """A 20-joint hand, its synergy space and the scenario points.

    Attributes
    ----------
    name : str
        E.g. ``"mpl roc:Power Grasp,Tip Grasp"``.
    hand : {"mpl", "human20"}
    synergy : SynergyMap
    open_position, closed_position, hold_position : ndarray, shape (M,)
    stopped_joints : tuple of int
        Joints the grasp object stops early.
    contact_fraction : float
        Where on the closing path the object meets the stopped joints.
    grasp_end : float
        How far along the path the grasp command goes before the grip.
    release_fraction : float
        Where on the path the release scenario's object (held in the whole hand) meets every joint
        that the path moves.
    """

    name: str
    hand: HandKind
    synergy: SynergyMap
    open_position: FloatArray
    closed_position: FloatArray
    hold_position: FloatArray
    stopped_joints: tuple[int, ...] = (1, 2, 3, 5, 6, 7)
    contact_fraction: float = 0.35
    grasp_end: float = 0.8
    release_fraction: float = 0.5
    closing: FloatArray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        g = self.synergy
        for name in ("open_position", "closed_position", "hold_position"):
            value = g.check_position(getattr(self, name), name)
            value.flags.writeable = False
            object.__setattr__(self, name, value)
        if not 0.0 < self.contact_fraction < self.grasp_end <= 1.0:
            raise ValueError("HandTask: needs 0 < contact_fraction < grasp_end <= 1")
        if not RELEASE_PATH_FRACTION < self.release_fraction < 1.0:
            raise ValueError(f"HandTask: needs {RELEASE_PATH_FRACTION} < release_fraction < 1")
        bad = [j for j in self.stopped_joints if not 0 <= j < g.n_joints]
        if bad or not self.stopped_joints:
            raise ValueError(f"HandTask: stopped_joints must be non-empty indices in 0..{g.n_joints - 1}")
        plant = self.plant(noise_sd=0.0)
        object.__setattr__(self, "closing", plant.closing_direction)

    def path(self, s: float) -> FloatArray:
        """Control-space point at fraction ``s`` of the closing path, shape ``(M,)``."""
        return self.open_position + s * (self.closed_position - self.open_position)

    @property
    def path_velocity(self) -> FloatArray:
        """Control-space velocity that traverses the closing path in 1 s, shape ``(M,)``."""
        return self.closed_position - self.open_position

    @property
    def contact(self) -> FloatArray:
        """Object contact angles, shape ``(N,)``: the stopped joints at ``G(path(contact_fraction))``."""
        out = np.full(self.synergy.n_joints, np.nan)
        q = self.synergy.joint_limits.clip(np.asarray(self.synergy(self.path(self.contact_fraction))))
        out[list(self.stopped_joints)] = q[list(self.stopped_joints)]
        return out

    @property
    def release_joints(self) -> tuple[int, ...]:
        """Joints the release object stops: those the path moves by more than 0.05 rad (within the
        joint limits) before ``release_fraction``."""
        lim, g = self.synergy.joint_limits, self.synergy
        q0 = lim.clip(np.asarray(g(self.open_position)))
        q1 = lim.clip(np.asarray(g(self.path(self.release_fraction))))
        return tuple(int(j) for j in np.flatnonzero(np.abs(q1 - q0) > RELEASE_DISTANCE))

    @property
    def release_contact(self) -> FloatArray:
        """Contact angles of the release object, shape ``(N,)``: :attr:`release_joints` at
        ``G(path(release_fraction))``, NaN elsewhere."""
        out = np.full(self.synergy.n_joints, np.nan)
        q = self.synergy.joint_limits.clip(np.asarray(self.synergy(self.path(self.release_fraction))))
        joints = list(self.release_joints)
        out[joints] = q[joints]
        return out

    def plant(self, noise_sd: float = DEFAULT_NOISE_SD, extra_delay: int = 0) -> KinematicHand:
        """The hand (no object placed; scenarios place theirs), closing the way the path closes."""
        factory = mpl_hand if self.hand == "mpl" else human20_hand
        return factory(
            self.synergy,
            open_position=self.open_position,
            closed_position=self.closed_position,
            noise_sd=noise_sd,
            extra_delay=extra_delay,
        )


def _steps(duration: float) -> int:
    return round(duration / DT)


def _jacobian(g: SynergyMap, p: FloatArray) -> FloatArray:
    # The map as the hand shows it: joints beyond a limit do not move.
    return np.asarray(JointLimitedSynergy(g).jacobian(p), dtype=np.float64)


def _room(g: SynergyMap, p: FloatArray, margin: float) -> BoolArray:
    q = np.asarray(g(p), dtype=np.float64)
    lim = g.joint_limits
    return np.asarray((q - lim.lower > margin) & (lim.upper - q > margin))


def grasp(task: HandTask) -> Scenario:
    """Close along the path to ``grasp_end`` at :data:`CLOSING_RATE`, then grip lightly until 5 s;
    the object stops the stopped joints at ``contact_fraction`` of the path."""
    v = task.path_velocity
    close_end = GRASP_START + task.grasp_end / CLOSING_RATE
    commands = schedule(
        _steps(GRASP_GRIP_END),
        task.synergy.n_controls,
        DT,
        [
            (GRASP_START, close_end, tuple(CLOSING_RATE * v)),
            (close_end, GRASP_GRIP_END, tuple(GRIP_RATE * v)),
        ],
    )
    return Scenario("grasp", commands, task.open_position.copy(), contact=task.contact, dt=DT)


def grasp_metrics(traj: Trajectory, task: HandTask) -> dict[str, float]:
    """Mismatch ``|p'_c - actual|`` in the hold window and how far the free joints closed.

    ``stopped_mismatch``: mean over the stopped joints (the object's fingers); ``free_mismatch``:
    over the others; ``hold_mismatch``: over all joints. ``contact_error``: mean distance of the
    stopped joints from the object. ``free_closure``: least-squares fraction of the free joints'
    path from open to ``G(path(grasp_end))`` that they actually covered (1 = closed as commanded).
    """
    g, t = task.synergy, traj.time
    mask = window(t, *GRASP_HOLD)
    stopped = np.zeros(g.n_joints, dtype=bool)
    stopped[list(task.stopped_joints)] = True
    mismatch = np.abs(traj.joint_command[mask] - traj.actual[mask])
    lim = g.joint_limits
    q_open = lim.clip(np.asarray(g(task.open_position)))
    q_end = lim.clip(np.asarray(g(task.path(task.grasp_end))))
    hold = window_mean(traj.actual, t, *GRASP_HOLD)
    span = (q_end - q_open)[~stopped]
    closure = float(span @ (hold - q_open)[~stopped] / (span @ span)) if span @ span > 0 else float("nan")
    return {
        "hold_mismatch": float(mismatch.mean()),
        "stopped_mismatch": float(mismatch[:, stopped].mean()),
        "free_mismatch": float(mismatch[:, ~stopped].mean()),
        "contact_error": float(np.mean(np.abs(hold[stopped] - task.contact[stopped]))),
        "free_closure": closure,
    }


def _reversal(task: HandTask, hold_s: float) -> float:
    return GRASP_START + task.release_fraction / CLOSING_RATE + hold_s


def release(task: HandTask, hold_s: float) -> Scenario:
    """Close onto an object held in the whole hand (:attr:`HandTask.release_contact`), keep
    commanding closure ``hold_s`` s after contact, then reverse at the same speed for 1.5 s."""
    reverse = _reversal(task, hold_s)
    v = CLOSING_RATE * task.path_velocity
    commands = schedule(
        _steps(reverse + 1.5),
        task.synergy.n_controls,
        DT,
        [(GRASP_START, reverse, tuple(v)), (reverse, reverse + 1.5, tuple(-v))],
    )
    contact = task.release_contact
    return Scenario(f"release_{hold_s:g}", commands, task.open_position.copy(), contact=contact, dt=DT)


def release_opening(traj: Trajectory, task: HandTask) -> FloatArray:
    """How far the hand has opened off the release object, in fractions of the closing path,
    shape ``(T,)``: 0 on the object, 1 once the object's joints are back where the path had them
    :data:`RELEASE_PATH_FRACTION` before the contact.

    The opening of :attr:`HandTask.release_joints` from the contact, projected (least squares) on
    the path's last :data:`RELEASE_PATH_FRACTION` before it. The projection weighs each joint by
    how far the path moves it there, so the joints that lead the hand's opening set the measure and
    a joint the path no longer moves at the contact counts for nothing.
    """
    joints = list(task.release_joints)
    lim, g = task.synergy.joint_limits, task.synergy
    contact = lim.clip(np.asarray(g(task.path(task.release_fraction))))[joints]
    before = lim.clip(np.asarray(g(task.path(task.release_fraction - RELEASE_PATH_FRACTION))))[joints]
    chord = before - contact
    if not chord @ chord > 0.0:
        raise ValueError(f"{task.name}: the closing path does not move the release joints before the contact")
    return np.asarray((traj.actual[:, joints] - contact) @ chord / (chord @ chord))


def release_latency(traj: Trajectory, task: HandTask, hold_s: float) -> float:
    """Seconds from the reversal until the hand has opened :data:`RELEASE_PATH_FRACTION` of its
    closing path off the object (:func:`release_opening` reaches 1; NaN if it never does)."""
    return first_time(release_opening(traj, task) >= 1.0, traj.time, _reversal(task, hold_s))


def joint_release_latency(traj: Trajectory, task: HandTask, hold_s: float) -> float:
    """Seconds from the reversal until the object's joints are, on average, :data:`RELEASE_DISTANCE`
    rad off the object (NaN if they never are).

    Every release joint weighs the same here, also those the path hardly moves at the contact, so
    this measure is bounded below by the slowest joints of the plant (see docs/hands.md).
    """
    joints = list(task.release_joints)
    opening = (task.release_contact[joints] - traj.actual[:, joints]) * task.closing[joints]
    return first_time(opening.mean(axis=1) >= RELEASE_DISTANCE, traj.time, _reversal(task, hold_s))


def along_direction(task: HandTask, margin: float = LIMIT_MARGIN) -> FloatArray:
    """Unit joint-space tangent of control dimension 1 at the hold posture, shape ``(N,)``.

    Joints within ``margin`` of a limit or beyond it are left out (the limit would cut the push
    short, and a joint beyond its limit does not move with p).
    """
    g = task.synergy
    tangent = _jacobian(g, task.hold_position)[:, 0] * _room(g, task.hold_position, margin)
    norm = float(np.linalg.norm(tangent))
    if norm == 0.0:
        raise ValueError(f"{task.name}: control dimension 1 does not move the hand at the hold posture")
    return tangent / norm * np.sign(tangent[np.argmax(np.abs(tangent))])


def interior_normal(g: SynergyMap, p: FloatArray, margin: float = LIMIT_MARGIN) -> FloatArray:
    """A unit direction ``(N,)`` orthogonal to the manifold at ``G(p)`` that leaves alone every joint
    within ``margin`` of a limit (a push there would be cut short by the limit).

    The left singular vector after the first M of ``J`` restricted to the joints with room, signed
    so that its largest entry is positive.
    """
    room = _room(g, p, margin)
    jac = _jacobian(g, p)[room]
    if jac.shape[0] <= g.n_controls:
        raise ValueError("interior_normal: too few joints away from their limits")
    u, _, _ = np.linalg.svd(jac)
    normal = np.zeros(g.n_joints)
    normal[room] = u[:, g.n_controls]
    return normal * np.sign(normal[np.argmax(np.abs(normal))])


def along(task: HandTask) -> Scenario:
    """Zero command at the hold posture; 1-2 s the hand is held :data:`PUSH_SIZE` along the
    tangent of control dimension 1; 2 s more."""
    return push_scenario("along", along_direction(task), PUSH_SIZE, task.hold_position, dt=DT)


def off(task: HandTask) -> Scenario:
    """As :func:`along`, pushed along :func:`interior_normal` instead."""
    normal = interior_normal(task.synergy, task.hold_position)
    return push_scenario("off", normal, PUSH_SIZE, task.hold_position, dt=DT)


def hold_noise(task: HandTask, duration: float = 10.0) -> Scenario:
    """Zero command for ``duration`` s at the hold posture, no object: only feedback noise acts."""
    commands = np.zeros((_steps(duration), task.synergy.n_controls))
    return Scenario("hold_noise", commands, task.hold_position.copy(), dt=DT)


def hold_noise_metrics(traj: Trajectory, task: HandTask) -> dict[str, float]:
    """``drift_rms``: RMS deviation of the actual joints from the start posture, rad;
    ``jitter_rms``: RMS sample-to-sample change of the joint command, rad."""
    start = task.synergy.joint_limits.clip(np.asarray(task.synergy(task.hold_position)))
    return {
        "drift_rms": rms(traj.actual - start),
        "jitter_rms": rms(np.diff(traj.joint_command, axis=0)),
    }
