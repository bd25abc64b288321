"""One closed-loop run of a controller on a physics-simulated hand through one scenario.

:func:`run_scenario` is :func:`sshc.scenarios.simulate.simulate` for the MuJoCo hands: the same
loop (reset at the scenario's start, feedback in, joint command out), with the scene's events
(let go, forces, torques) in place of the kinematic pushes, and a :class:`GraspRun` that also
records contact and actuator forces, the object and the full MuJoCo state.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sshc._validate import FloatArray
from sshc.controllers.base import Controller
from sshc.estimation.defaults import default_params
from sshc.estimation.model import SSHCParams
from sshc.scenarios import study
from sshc.scenarios.simulate import closed_loop
from sshc.sim.plant import PARTS, MujocoHand
from sshc.sim.scenarios import SimScenario
from sshc.sim.setups import HandSetup, SimConfig
from sshc.synergy.base import SynergyMap

__all__ = ["CONTACT_THRESHOLD", "CONTROLLERS", "GraspRun", "make_controller", "run_scenario"]

#: The controllers of the physics-simulated study (names of :data:`sshc.scenarios.study.CONTROLLERS`).
CONTROLLERS: tuple[str, ...] = ("sshc", "integrator", "inverse_feedback")
#: Normal force (N) above which a hand part counts as touching.
CONTACT_THRESHOLD = 0.01


@dataclass(frozen=True)
class GraspRun:
    """One closed-loop run, time-major (``T`` samples, ``N`` joints, ``M`` controls, ``P`` parts).

    ``contact_force`` (T, P) normal force per part of :data:`~sshc.sim.plant.PARTS`;
    ``qpos`` (T, nq) the full MuJoCo state positions, for rendering afterwards.
    """

    hand: str
    scenario: str
    controller: str
    time: FloatArray
    commands: FloatArray
    joint_command: FloatArray
    actual: FloatArray
    feedback: FloatArray
    position: FloatArray
    contact_force: FloatArray
    actuator_force: FloatArray
    object_pos: FloatArray
    qpos: FloatArray
    phases: dict[str, tuple[int, int]]

    def touching(self, threshold: float = CONTACT_THRESHOLD) -> np.ndarray:
        """Boolean ``(T, P)``: which parts touch an object at each sample."""
        return self.contact_force > threshold


def make_controller(name: str, synergy: SynergyMap, config: SimConfig) -> Controller:
    """One of :data:`CONTROLLERS` (:func:`sshc.scenarios.study.make_controller`): the SSHC with
    default tuning (``R_f = noise_sd**2``) and the default features, the integrator, or inverse
    feedback clipped to the control box."""
    if name not in CONTROLLERS:
        raise ValueError(f"controller: expected one of {CONTROLLERS}, got {name!r}")

    def params(adaptive: bool) -> SSHCParams:
        return default_params(
            synergy, feedback_variance=config.noise_sd**2, q_p_scale=config.q_p_scale, dt=config.dt
        )

    return study.make_controller(name, synergy, params=params, clip_to_box=True, dt=config.dt)


def run_scenario(
    hand: HandSetup,
    scenario: SimScenario,
    controller: str,
    config: SimConfig,
    *,
    apply_events: bool = True,
    plant: MujocoHand | None = None,
) -> GraspRun:
    """Run ``scenario`` closed loop with ``controller`` (a name of
    :data:`CONTROLLERS`) on a fresh plant of ``hand`` (seeded by config).

    ``apply_events=False`` runs the same commands without torques and forces (the paired reference
    of a push trial: same seed, same feedback noise).
    """
    g = hand.synergy
    if plant is None:
        plant = hand.make_plant(
            scenario.objects, noise_sd=config.noise_sd, feedback_delay=config.feedback_delay, dt=config.dt
        )
    ctrl = make_controller(controller, g, config)
    n_steps = scenario.commands.shape[0]
    rec = {
        "actuator_force": np.empty((n_steps, g.n_joints)),
        "contact_force": np.empty((n_steps, len(PARTS))),
        "object_pos": np.full((n_steps, 3), np.nan),
    }
    rec["qpos"] = np.empty((n_steps, plant.model.nq))
    sim = plant

    def events(k: int) -> None:
        if scenario.let_go_at is not None and k == scenario.let_go_at:
            sim.let_go()
        if not apply_events:
            return
        if scenario.force is not None and k == scenario.force[0]:
            sim.apply_force(scenario.force[2], scenario.force[3], scenario.force[1])
        if scenario.torque is not None and k == scenario.torque[0]:
            sim.apply_torque(scenario.torque[2], scenario.torque[1])

    def record(k: int) -> None:
        rec["actuator_force"][k] = sim.actuator_forces
        forces = sim.contact_forces()
        rec["contact_force"][k] = [forces[p] for p in PARTS]
        if sim.objects:
            rec["object_pos"][k] = sim.object_position()
        rec["qpos"][k] = sim.data.qpos

    cmds, start = scenario.commands, scenario.start_position
    out = closed_loop(ctrl, plant, cmds, start, config.seed, before_step=events, after_step=record)
    return GraspRun(
        hand.name,
        scenario.name,
        controller,
        np.arange(1, n_steps + 1) * config.dt,
        scenario.commands,
        phases=dict(scenario.phases),
        **out,
        **rec,
    )
