"""First physics scenario: the MPL-like hand closing on the slot object from 2-D velocity commands.

The control space is two MiniVIE ROC tables superposed (:class:`~sshc.synergy.roc.CombinedRocSynergy`):
dimension 1 "Power Grasp" closes every finger, dimension 2 "Middle" flexes the middle finger alone
(the paper's dimension 2). Every controller models the hand with the map clipped to the joint
limits (:class:`~sshc.synergy.limited.JointLimitedSynergy`). The SSHC uses
:func:`~sshc.estimation.defaults.default_params` with ``R_f`` the feedback noise variance and the
20-joint evaluation's ``Q_p`` scale (:data:`~sshc.scenarios.evaluate.HAND_Q_P_SCALE`).

The full grasp: from the open hand, command ``v_c = (closing_speed, 0)`` for ``close_s`` seconds,
then ``v_c = 0`` for ``hold_s`` seconds. Measured: contact force per finger over time, hold
mismatch (commanded minus actual joint angles) over the last ``hold_s`` seconds, grip force
(sum of the servo torque magnitudes).
"""

from __future__ import annotations

import os
import time
from dataclasses import asdict, dataclass

import numpy as np

from sshc._validate import FloatArray, as_positive
from sshc.controllers.base import Controller
from sshc.controllers.integrator import IntegratorController
from sshc.controllers.sshc import SSHController
from sshc.estimation.defaults import default_params
from sshc.scenarios.evaluate import HAND_Q_P_SCALE
from sshc.sim.mpl_model import FINGERS, slot_object
from sshc.sim.plant import MujocoHand
from sshc.synergy.base import SynergyMap
from sshc.synergy.limited import JointLimitedSynergy
from sshc.synergy.roc import CombinedRocSynergy, read_roc_tables

__all__ = [
    "PARTS",
    "SLOT_TABLES",
    "SimRun",
    "SlotGraspConfig",
    "SlotGraspMetrics",
    "benchmark_real_time_factor",
    "make_controller",
    "run_slot_grasp",
    "slot_grasp_metrics",
    "slot_synergy",
]

#: The two ROC tables of the slot scenario's control space, in dimension order.
SLOT_TABLES: tuple[str, str] = ("Power Grasp", "Middle")
#: Hand parts whose contacts are recorded, in column order of :attr:`SimRun.contact_force`.
PARTS: tuple[str, ...] = (*FINGERS, "palm")


def slot_synergy(roc_path: str | os.PathLike[str]) -> JointLimitedSynergy:
    """The 2-D control space of :data:`SLOT_TABLES` from ``mpl_gen3_roc.xml``, joint-limited."""
    tables = read_roc_tables(roc_path)
    return JointLimitedSynergy(CombinedRocSynergy.from_names(tables, SLOT_TABLES))


@dataclass(frozen=True)
class SlotGraspConfig:
    """Settings of the slot-object full grasp (times in s, speed in control units per s)."""

    noise_sd: float = 0.05
    feedback_delay: int = 1
    closing_speed: float = 0.5
    close_s: float = 2.4
    hold_s: float = 1.0
    q_p_scale: float = HAND_Q_P_SCALE
    dt: float = 0.02
    start_position: tuple[float, float] = (0.0, 1.0)

    def __post_init__(self) -> None:
        for name in ("noise_sd", "closing_speed", "close_s", "hold_s", "q_p_scale", "dt"):
            as_positive(name, getattr(self, name))

    @property
    def n_close(self) -> int:
        return round(self.close_s / self.dt)

    @property
    def n_steps(self) -> int:
        return self.n_close + round(self.hold_s / self.dt)

    def commands(self) -> FloatArray:
        """Velocity commands ``(T, 2)``: closing along dimension 1, then still."""
        v = np.zeros((self.n_steps, 2))
        v[: self.n_close, 0] = self.closing_speed
        return v


@dataclass(frozen=True)
class SimRun:
    """One closed-loop run, time-major: ``T`` samples, ``N = 20`` joints, ``M`` controls.

    ``time`` (T,), ``commands`` (T, M), ``joint_command`` (T, N), ``actual`` (T, N),
    ``feedback`` (T, N), ``position`` (T, M) the controller's control-space position,
    ``contact_force`` (T, len(PARTS)) normal force per hand part (N), ``actuator_force`` (T, N)
    servo torques (N m), ``object_pos`` (T, 3) world position of the object (m).
    """

    time: FloatArray
    commands: FloatArray
    joint_command: FloatArray
    actual: FloatArray
    feedback: FloatArray
    position: FloatArray
    contact_force: FloatArray
    actuator_force: FloatArray
    object_pos: FloatArray


def make_controller(name: str, synergy: SynergyMap, config: SlotGraspConfig) -> Controller:
    """``"sshc"`` (default tuning, ``R_f = noise_sd**2``) or ``"integrator"`` on ``synergy``."""
    if name == "sshc":
        params = default_params(
            synergy, feedback_variance=config.noise_sd**2, q_p_scale=config.q_p_scale, dt=config.dt
        )
        return SSHController(params)
    if name == "integrator":
        return IntegratorController(synergy, dt=config.dt)
    raise ValueError(f"controller: expected 'sshc' or 'integrator', got {name!r}")


def run_slot_grasp(
    controller: Controller, plant: MujocoHand, config: SlotGraspConfig, seed: int | np.random.Generator
) -> SimRun:
    """Close ``controller`` on ``plant`` (which holds the slot object) as ``config`` says."""
    g = controller.synergy
    commands = config.commands()
    n_steps, n, m = commands.shape[0], g.n_joints, g.n_controls
    start = g.check_position(np.asarray(config.start_position, dtype=np.float64), "start_position")
    feedback = plant.reset(seed=seed, posture=g(start))
    controller.reset(start)
    rec = {k: np.empty((n_steps, n)) for k in ("joint_command", "actual", "feedback", "actuator_force")}
    position = np.empty((n_steps, m))
    contact = np.empty((n_steps, len(PARTS)))
    object_pos = np.full((n_steps, 3), np.nan)
    for k in range(n_steps):
        rec["feedback"][k] = feedback
        command = controller.step(feedback, commands[k])
        feedback = plant.step(command)
        rec["joint_command"][k] = command
        rec["actual"][k] = plant.actual
        rec["actuator_force"][k] = plant.actuator_forces
        forces = plant.contact_forces()
        contact[k] = [forces[p] for p in PARTS]
        if plant.objects:
            object_pos[k] = plant.object_position()
        position[k] = controller.position
    time_s = np.arange(n_steps) * config.dt
    return SimRun(time_s, commands, position=position, contact_force=contact, object_pos=object_pos, **rec)


@dataclass(frozen=True)
class SlotGraspMetrics:
    """What :func:`slot_grasp_metrics` measures; per-part dicts are keyed by :data:`PARTS`.

    Attributes
    ----------
    first_contact_s : dict of str to float or None
        First time with normal force above the threshold (None: never).
    contact_fraction_hold : dict of str to float
        Fraction of the hold samples in contact.
    contact_force_hold : dict of str to float
        Mean normal force over the hold, N.
    hold_mismatch : float
        Mean over the hold and all joints of ``|commanded - actual|``, rad.
    finger_mismatch : dict of str to float
        The same per finger (its 4 joints), keyed by :data:`~sshc.sim.mpl_model.FINGERS`.
    grip_force : float
        Mean over the hold of ``sum |servo torque|``, N m.
    """

    first_contact_s: dict[str, float | None]
    contact_fraction_hold: dict[str, float]
    contact_force_hold: dict[str, float]
    hold_mismatch: float
    finger_mismatch: dict[str, float]
    grip_force: float

    def as_dict(self) -> dict[str, object]:
        """Plain dictionary (JSON-ready)."""
        return asdict(self)


def slot_grasp_metrics(run: SimRun, config: SlotGraspConfig, threshold: float = 0.01) -> SlotGraspMetrics:
    """Contacts per part, hold mismatch and grip force of a :func:`run_slot_grasp` run.

    ``threshold`` is the normal force (N) above which a part counts as touching; the hold is
    the last ``config.hold_s`` seconds.
    """
    hold = slice(config.n_close, config.n_steps)
    touching = run.contact_force > threshold
    first = {
        part: (float(run.time[np.argmax(touching[:, i])]) if touching[:, i].any() else None)
        for i, part in enumerate(PARTS)
    }
    err = np.abs(run.joint_command[hold] - run.actual[hold])
    return SlotGraspMetrics(
        first_contact_s=first,
        contact_fraction_hold={p: float(touching[hold, i].mean()) for i, p in enumerate(PARTS)},
        contact_force_hold={p: float(run.contact_force[hold, i].mean()) for i, p in enumerate(PARTS)},
        hold_mismatch=float(err.mean()),
        finger_mismatch={f: float(err[:, 4 * i : 4 * i + 4].mean()) for i, f in enumerate(FINGERS)},
        grip_force=float(np.abs(run.actuator_force[hold]).sum(axis=1).mean()),
    )


def benchmark_real_time_factor(n_steps: int = 500, seed: int = 0) -> float:
    """Simulated seconds per wall-clock second of the hand closing on the slot object.

    Runs the plant alone (no controller) with a slow closing command sweep, prints one line and
    returns the factor. Timing only; nothing asserts on it.
    """
    plant = MujocoHand(objects=(slot_object(),), noise_sd=0.05)
    plant.reset(seed=seed)
    lower, upper = plant.model.actuator_ctrlrange.T
    start = time.perf_counter()
    for k in range(n_steps):
        plant.step(lower + (upper - lower) * 0.5 * k / max(n_steps - 1, 1))
        plant.contact_forces()
    wall = time.perf_counter() - start
    factor = n_steps * plant.dt / wall
    print(f"MPL-like hand, slot object: {factor:.1f} x real time ({n_steps} steps of {plant.dt} s)")
    return factor
