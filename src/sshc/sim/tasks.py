"""Grasp tasks on the MPL-like hand: pinch-then-full-grasp of the slot object, cylinder pull test.

Both use the 2-D control space of :func:`sshc.sim.scenarios.slot_synergy` ("Power Grasp" closes
every finger, "Middle" flexes the middle finger alone) and start at ``p = (0, 1)``: the middle
finger starts pre-flexed so that a negative ``v_c2`` can extend it again (the paper's way of
holding it back). The "Middle" table moves the middle MCP by only 0.5 rad, which on the default
slot object is not enough to keep it off the object while index and thumb close; the measured
contacts say so and nothing here claims otherwise.

Pinch-then-full-grasp: ``v_c = (closing, -hold_back)`` for ``pinch_s``, still for ``hold_s``
(the pinch hold), then ``v_c = (closing, +hold_back)`` for ``full_s`` and still for ``hold_s``
(the full-grasp hold). Pull test: close along dimension 1 on a cylinder lying across the palm,
then push the object away from the palm with ``pull_force`` newtons for ``pull_s`` seconds
(``xfrc_applied``) and measure its displacement.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from sshc._validate import FloatArray
from sshc.controllers.base import Controller
from sshc.controllers.integrator import IntegratorController
from sshc.controllers.inverse_feedback import InverseFeedbackController
from sshc.controllers.sshc import SSHController
from sshc.estimation.defaults import default_params
from sshc.scenarios.evaluate import HAND_Q_P_SCALE
from sshc.sim.mpl_model import FINGERS, ObjectSpec, slot_object
from sshc.sim.plant import MujocoHand
from sshc.sim.scenarios import PARTS, SimRun
from sshc.synergy.base import SynergyMap

__all__ = [
    "CONTROLLERS",
    "TaskConfig",
    "cylinder_object",
    "make_task_controller",
    "phase_metrics",
    "pinch_full_metrics",
    "pull_metrics",
    "run_named",
    "run_task",
]

#: Controller names accepted by :func:`make_task_controller`.
CONTROLLERS: tuple[str, ...] = ("sshc", "integrator", "inverse_feedback")


@dataclass(frozen=True)
class TaskConfig:
    """Timing (s), speeds (control units per s) and noise of both tasks."""

    noise_sd: float = 0.05
    dt: float = 0.02
    closing_speed: float = 0.5
    hold_back_speed: float = 1.0
    pinch_s: float = 1.8
    full_s: float = 1.0
    hold_s: float = 0.6
    pull_force: float = 2.0
    pull_s: float = 1.0
    start_position: tuple[float, float] = (0.0, 1.0)
    q_p_scale: float = HAND_Q_P_SCALE

    def as_dict(self) -> dict[str, object]:
        """Plain dictionary (JSON-ready)."""
        return asdict(self)

    def _n(self, seconds: float) -> int:
        return round(seconds / self.dt)

    def pinch_full_commands(self) -> tuple[FloatArray, dict[str, slice]]:
        """Commands ``(T, 2)`` and the sample slices of the phases ``"pinch_hold"``, ``"full_hold"``."""
        lengths = [self._n(s) for s in (self.pinch_s, self.hold_s, self.full_s, self.hold_s)]
        v = np.zeros((sum(lengths), 2))
        a, b, c = np.cumsum(lengths)[:3]
        v[:a] = (self.closing_speed, -self.hold_back_speed)
        v[b:c] = (self.closing_speed, self.hold_back_speed)
        return v, {"pinch_hold": slice(a, b), "full_hold": slice(c, v.shape[0])}

    def pull_commands(self) -> tuple[FloatArray, dict[str, slice]]:
        """Commands ``(T, 2)`` (close, hold, pull) and slices ``"hold"`` and ``"pull"``."""
        close = self._n(1.0 / self.closing_speed + 0.4)
        hold, pull = self._n(self.hold_s), self._n(self.pull_s)
        v = np.zeros((close + hold + pull, 2))
        v[:close, 0] = self.closing_speed
        return v, {"hold": slice(close, close + hold), "pull": slice(close + hold, close + hold + pull)}


def cylinder_object(mass: float = 0.1) -> ObjectSpec:
    """A 20 mm radius, 80 mm long cylinder lying across the palm (axis along ``x``), resting on it.

    Measured: closing along "Power Grasp" from ``(0, 1)`` the fingers do not touch it at this
    placement, so the pull test lifts it freely; a placement that the hand encloses is still open.
    """
    return ObjectSpec(
        "cylinder", (0.0, 0.06, 0.021), (0.02, 0.04), mass=mass, euler_deg=(0.0, 90.0, 0.0), name="cylinder"
    )


def make_task_controller(name: str, synergy: SynergyMap, config: TaskConfig) -> Controller:
    """One of :data:`CONTROLLERS` on ``synergy``; inverse feedback clips to the control box."""
    if name == "sshc":
        params = default_params(
            synergy, feedback_variance=config.noise_sd**2, q_p_scale=config.q_p_scale, dt=config.dt
        )
        return SSHController(params)
    if name == "integrator":
        return IntegratorController(synergy, dt=config.dt)
    if name == "inverse_feedback":
        return InverseFeedbackController(synergy, dt=config.dt, clip_to_box=True)
    raise ValueError(f"controller: expected one of {CONTROLLERS}, got {name!r}")


def run_task(
    controller: Controller,
    plant: MujocoHand,
    commands: FloatArray,
    config: TaskConfig,
    seed: int,
    pull: slice | None = None,
) -> SimRun:
    """Run ``commands`` ``(T, 2)`` from ``config.start_position``; push the object during ``pull``.

    The push is ``config.pull_force`` newtons along the palm normal (away from the palm) on the
    first object's centre of mass, through ``xfrc_applied``.
    """
    g = controller.synergy
    n_steps, n, m = commands.shape[0], g.n_joints, g.n_controls
    start = np.asarray(config.start_position, dtype=np.float64)
    feedback = plant.reset(seed=seed, posture=g(start))
    controller.reset(start)
    rec = {k: np.empty((n_steps, n)) for k in ("joint_command", "actual", "feedback", "actuator_force")}
    position, contact = np.empty((n_steps, m)), np.empty((n_steps, len(PARTS)))
    object_pos = np.full((n_steps, 3), np.nan)
    body = plant.model.body(plant.objects[0].name).id if plant.objects else -1
    normal = plant.data.xmat[plant.model.body("palm").id].reshape(3, 3)[:, 2].copy()
    for k in range(n_steps):
        if pull is not None and body >= 0:
            pushing = pull.start <= k < pull.stop
            plant.data.xfrc_applied[body, :3] = config.pull_force * normal if pushing else 0.0
        rec["feedback"][k] = feedback
        command = controller.step(feedback, commands[k])
        feedback = plant.step(command)
        rec["joint_command"][k], rec["actual"][k] = command, plant.actual
        rec["actuator_force"][k] = plant.actuator_forces
        forces = plant.contact_forces()
        contact[k] = [forces[p] for p in PARTS]
        if plant.objects:
            object_pos[k] = plant.object_position()
        position[k] = controller.position
    if body >= 0:
        plant.data.xfrc_applied[body, :] = 0.0
    time_s = np.arange(n_steps) * config.dt
    return SimRun(time_s, commands, position=position, contact_force=contact, object_pos=object_pos, **rec)


def phase_metrics(run: SimRun, phase: slice, threshold: float = 0.01) -> dict[str, float]:
    """Contact fraction and mean force per part, mismatch per finger and grip force over ``phase``."""
    touching = run.contact_force[phase] > threshold
    err = np.abs(run.joint_command[phase] - run.actual[phase])
    out: dict[str, float] = {}
    for i, part in enumerate(PARTS):
        out[f"contact_{part}"] = float(touching[:, i].mean())
        out[f"force_{part}"] = float(run.contact_force[phase, i].mean())
    for i, finger in enumerate(FINGERS):
        out[f"mismatch_{finger}"] = float(err[:, 4 * i : 4 * i + 4].mean())
    out["mismatch_all"] = float(err.mean())
    out["grip_force"] = float(np.abs(run.actuator_force[phase]).sum(axis=1).mean())
    return out


def pinch_full_metrics(run: SimRun, phases: dict[str, slice]) -> dict[str, float]:
    """:func:`phase_metrics` of the pinch hold and the full-grasp hold, keys prefixed by phase."""
    return {f"{name}_{k}": v for name, s in phases.items() for k, v in phase_metrics(run, s).items()}


def pull_metrics(run: SimRun, phases: dict[str, slice]) -> dict[str, float]:
    """Hold metrics plus the object's displacement (m) from the end of the hold to the end of the pull."""
    out = {f"hold_{k}": v for k, v in phase_metrics(run, phases["hold"]).items()}
    before = run.object_pos[phases["hold"].stop - 1]
    out["pull_displacement"] = float(np.linalg.norm(run.object_pos[phases["pull"].stop - 1] - before))
    out["pull_max_displacement"] = float(
        np.max(np.linalg.norm(run.object_pos[phases["pull"]] - before, axis=1))
    )
    return out


def run_named(
    scenario: str, controller: str, synergy: SynergyMap, config: TaskConfig, seed: int
) -> tuple[SimRun, dict[str, float], dict[str, slice]]:
    """Run ``scenario`` (``"pinch_full"`` or ``"pull"``) with ``controller``; (run, metrics, phases)."""
    if scenario not in ("pinch_full", "pull"):
        raise ValueError(f"scenario: expected 'pinch_full' or 'pull', got {scenario!r}")
    ctrl = make_task_controller(controller, synergy, config)
    if scenario == "pinch_full":
        commands, phases = config.pinch_full_commands()
        plant = MujocoHand(objects=(slot_object(),), noise_sd=config.noise_sd)
        run = run_task(ctrl, plant, commands, config, seed)
        return run, pinch_full_metrics(run, phases), phases
    commands, phases = config.pull_commands()
    plant = MujocoHand(objects=(cylinder_object(),), noise_sd=config.noise_sd)
    run = run_task(ctrl, plant, commands, config, seed, pull=phases["pull"])
    return run, pull_metrics(run, phases), phases
