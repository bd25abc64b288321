"""Grasp scenarios on the physics-simulated hands, for the SSHC and both baselines, with their metrics.

A :class:`HandSetup` bundles a hand (plant factory), its control space, its objects (palm frame)
and the direction of the pull test. :func:`mpl_setup` is the MPL-like hand with the 2-D ROC space
of :func:`~sshc.sim.synergies.mpl_pinch_synergy`; :func:`sshc.sim.shadow.shadow_setup` the
Shadow hand. Scenarios (all from the open hand at ``p = 0``, velocity commands only):

``pinch_full``
    The paper's Fig. 5 on the slot object: close along dimension 1 while extending the middle
    finger (``v_c2 < 0``) - a pinch with index and thumb - hold with a light closing command,
    then bring the middle finger in (``v_c2 > 0``) for the full grasp and hold again.
``pull``
    Power-grasp the cylinder (presented to the hand, let go when closing ends), hold, then pull
    it toward the fingertips with ``pull_force`` newtons for ``pull_s`` seconds.
``push_along`` / ``push_off``
    At a fixed half-closed posture (zero command), apply joint torques for ``push_s`` seconds
    along the synergy manifold (the tangent of dimension 1) or off it (its normal), then let go:
    retained fraction (along) and residual fraction (off) of the push's displacement 1 s later
    (mean over 0.9-1.1 s after it ends),
    measured against the same run without the torque.
``release``
    Full grasp of the slot object, hold while still squeezing (``v_c1 > 0``) for ``squeeze_s``,
    then open: the release latency is the time until no long finger touches the object (the
    thumb's own latency is reported apart: on the mounted slot object it can catch on the far
    face while opening); NaN (``null`` in JSON) means not released within the phase.

Every time that never happened (a first contact, a return, a release) is NaN, never a sentinel.

Metrics are plain floats keyed by name; :func:`run_all` returns the project's JSON shape
``{"config": {...}, "scenarios": {SCENARIO: {CONTROLLER: {METRIC: value}}}}``.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from sshc._progress import ProgressFn, ticker
from sshc._validate import FloatArray
from sshc.controllers.base import Controller
from sshc.controllers.integrator import IntegratorController
from sshc.controllers.inverse_feedback import InverseFeedbackController
from sshc.controllers.sshc import SSHController, default_features, describe_features
from sshc.estimation.defaults import default_params
from sshc.scenarios.evaluate import HAND_Q_P_SCALE
from sshc.scenarios.pushes import manifold_normal
from sshc.sim.mpl_model import FINGERS, ObjectSpec, slot_object
from sshc.sim.plant import PARTS, MujocoHand
from sshc.synergy.base import SynergyMap

__all__ = [
    "CONTROLLERS",
    "SCENARIOS",
    "GraspRun",
    "HandSetup",
    "SimConfig",
    "SimScenario",
    "benchmark_real_time_factor",
    "build_scenario",
    "make_controller",
    "mpl_cylinder",
    "mpl_setup",
    "run_all",
    "run_one",
    "run_scenario",
    "scenario_metrics",
]

CONTROLLERS: tuple[str, ...] = ("sshc", "integrator", "inverse_feedback")
SCENARIOS: tuple[str, ...] = ("pinch_full", "pull", "push_along", "push_off", "release")
#: Normal force (N) above which a hand part counts as touching.
CONTACT_THRESHOLD = 0.01


@dataclass(frozen=True)
class SimConfig:
    """Noise, timing (s), speeds (control units per s), forces (N) and torques (N m) of the scenarios.

    ``time_scale`` stretches or shortens every phase (tests use short horizons).
    """

    noise_sd: float = 0.05
    feedback_delay: int = 1
    dt: float = 0.02
    seed: int = 0
    q_p_scale: float = HAND_Q_P_SCALE
    closing_speed: float = 0.5
    separation_speed: float = 2.0
    hold_closing: float = 0.05
    pinch_s: float = 2.4
    full_s: float = 1.2
    hold_s: float = 1.0
    pull_close_s: float = 2.0
    pull_force: float = 2.0
    pull_s: float = 1.0
    push_position: tuple[float, ...] = (0.4, 0.0)
    push_torque: float = 0.3
    push_s: float = 1.0
    after_push_s: float = 1.5
    squeeze_s: float = 1.0
    open_speed: float = 1.0
    time_scale: float = 1.0

    def as_dict(self) -> dict[str, object]:
        """Plain dictionary (JSON-ready), with the features the SSHC runs with."""
        return asdict(self) | {"features": {"sshc": describe_features(default_features())}}

    def n(self, seconds: float) -> int:
        """Samples in ``seconds`` of scenario time (scaled by ``time_scale``), at least 1."""
        return max(1, round(seconds * self.time_scale / self.dt))


@dataclass(frozen=True)
class HandSetup:
    """A hand to run the scenarios on.

    ``make_plant(objects, noise_sd, feedback_delay, dt)`` builds the plant; ``objects`` maps
    ``"slot"``, ``"cylinder"`` to :class:`ObjectSpec` placements in its palm frame;
    ``pull_direction`` is a world-frame unit vector (toward the fingertips); ``finger_joints``
    maps each finger to its joint indices (for per-finger mismatch); ``stopped_early`` names
    the fingers that the slot object stops before the others (its step); ``pull_close_s``
    overrides :attr:`SimConfig.pull_close_s` (how long the user closes on the cylinder).
    """

    name: str
    synergy: SynergyMap
    make_plant: Callable[..., MujocoHand]
    objects: Mapping[str, ObjectSpec]
    pull_direction: tuple[float, float, float]
    finger_joints: Mapping[str, tuple[int, ...]]
    stopped_early: tuple[str, ...] = ("middle",)
    pull_close_s: float | None = None
    info: Mapping[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class SimScenario:
    """Commands ``(T, M)``, start position, scene, events and named phases (sample ranges)."""

    name: str
    commands: FloatArray
    start_position: FloatArray
    objects: tuple[ObjectSpec, ...]
    phases: dict[str, tuple[int, int]]
    let_go_at: int | None = None
    force: tuple[int, int, str, tuple[float, float, float]] | None = None
    torque: tuple[int, int, FloatArray] | None = None
    direction: FloatArray | None = None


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
    """One of :data:`CONTROLLERS`: the SSHC with default tuning (``R_f = noise_sd**2``), the
    integrator, or inverse feedback clipped to the control box."""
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


def _velocity(v: Sequence[float], m: int) -> FloatArray:
    """``(v1, v2)`` as an M-vector: dimensions beyond 2 (the Shadow hand's thumb opposition) move
    with dimension 1."""
    out = np.full(m, float(v[0]))
    out[: min(m, len(v))] = np.asarray(v, dtype=np.float64)[:m]
    return out


def _segments(parts: Sequence[tuple[int, Sequence[float]]], m: int) -> tuple[FloatArray, list[int]]:
    rows = [np.tile(_velocity(v, m), (k, 1)) for k, v in parts]
    return np.concatenate(rows), [int(x) for x in np.cumsum([k for k, _ in parts])]


def _tangent(g: SynergyMap, p: FloatArray) -> FloatArray:
    col = np.asarray(g.jacobian(p), dtype=np.float64)[:, 0]
    return col / np.linalg.norm(col)


def build_scenario(name: str, hand: HandSetup, config: SimConfig) -> SimScenario:
    """The commands, scene and events of scenario ``name`` (one of :data:`SCENARIOS`) on ``hand``."""
    g, c, n = hand.synergy, config, config.n
    m = g.n_controls
    start = g.control_box.clip(np.zeros(m))
    close, hold = (c.closing_speed, 0.0), (c.hold_closing, 0.0)
    if name == "pinch_full":
        sep = c.separation_speed
        t_sep = max(1, round(1.0 / sep / c.dt))  # reach p2 = -1 at the separation speed
        cmds, ends = _segments(
            [
                (t_sep, (c.closing_speed, -sep)),
                (max(1, n(c.pinch_s) - t_sep), close),
                (n(c.hold_s), hold),
                (n(c.full_s), (c.hold_closing, 1.0)),
                (n(c.hold_s), hold),
            ],
            m,
        )
        phases = {"pinch_hold": (ends[1], ends[2]), "full_hold": (ends[3], ends[4])}
        return SimScenario(name, cmds, start, (hand.objects["slot"],), phases)
    if name == "pull":
        cmds, ends = _segments(
            [(n(hand.pull_close_s or c.pull_close_s), close), (n(c.hold_s * 0.6), hold), (n(c.pull_s), hold)],
            m,
        )
        phases = {"hold": (ends[0], ends[1]), "pull": (ends[1], ends[2])}
        force = tuple(float(c.pull_force * x) for x in hand.pull_direction)
        obj = hand.objects["cylinder"]
        return SimScenario(
            name,
            cmds,
            start,
            (obj,),
            phases,
            let_go_at=ends[0],
            force=(ends[1], ends[2] - ends[1], obj.name, (force[0], force[1], force[2])),
        )
    if name in ("push_along", "push_off"):
        p = g.check_position(np.resize(np.asarray(c.push_position, dtype=np.float64), m), "push_position")
        direction = _tangent(g, p) if name == "push_along" else manifold_normal(g, p)
        settle, push, after = n(0.5), n(c.push_s), n(c.after_push_s)
        cmds = np.zeros((settle + push + after, m))
        end = cmds.shape[0]
        phases = {"before": (0, settle), "push": (settle, settle + push), "after": (settle + push, end)}
        return SimScenario(
            name,
            cmds,
            p,
            (),
            phases,
            torque=(settle, push, c.push_torque * direction),
            direction=direction,
        )
    if name == "release":
        cmds, ends = _segments(
            [
                (n(c.pinch_s), close),
                (n(c.squeeze_s), hold),
                (n(c.hold_s * 1.5), (-c.open_speed, 0.0)),
            ],
            m,
        )
        phases = {"hold": (ends[0], ends[1]), "open": (ends[1], ends[2])}
        return SimScenario(name, cmds, start, (hand.objects["slot"],), phases)
    raise ValueError(f"scenario: expected one of {SCENARIOS}, got {name!r}")


def run_scenario(
    hand: HandSetup,
    scenario: SimScenario,
    controller: str,
    config: SimConfig,
    *,
    apply_events: bool = True,
    plant: MujocoHand | None = None,
) -> GraspRun:
    """Run ``scenario`` closed loop with ``controller`` on a fresh plant of ``hand`` (seeded by config).

    ``apply_events=False`` runs the same commands without torques and forces (the paired reference
    of a push trial: same seed, same feedback noise).
    """
    g = hand.synergy
    if plant is None:
        plant = hand.make_plant(
            scenario.objects, noise_sd=config.noise_sd, feedback_delay=config.feedback_delay, dt=config.dt
        )
    ctrl = make_controller(controller, g, config)
    n_steps, n, m = scenario.commands.shape[0], g.n_joints, g.n_controls
    feedback = plant.reset(seed=config.seed, posture=g(scenario.start_position))
    ctrl.reset(scenario.start_position)
    rec = {k: np.empty((n_steps, n)) for k in ("joint_command", "actual", "feedback", "actuator_force")}
    position, contact = np.empty((n_steps, m)), np.empty((n_steps, len(PARTS)))
    object_pos = np.full((n_steps, 3), np.nan)
    qpos = np.empty((n_steps, plant.model.nq))
    for k in range(n_steps):
        if apply_events:
            if scenario.let_go_at is not None and k == scenario.let_go_at:
                plant.let_go()
            if scenario.force is not None and k == scenario.force[0]:
                plant.apply_force(scenario.force[2], scenario.force[3], scenario.force[1])
            if scenario.torque is not None and k == scenario.torque[0]:
                plant.apply_torque(scenario.torque[2], scenario.torque[1])
        elif scenario.let_go_at is not None and k == scenario.let_go_at:
            plant.let_go()
        rec["feedback"][k] = feedback
        command = ctrl.step(feedback, scenario.commands[k])
        feedback = plant.step(command)
        rec["joint_command"][k], rec["actual"][k] = command, plant.actual
        rec["actuator_force"][k] = plant.actuator_forces
        forces = plant.contact_forces()
        contact[k] = [forces[p] for p in PARTS]
        if plant.objects:
            object_pos[k] = plant.object_position()
        position[k] = ctrl.position
        qpos[k] = plant.data.qpos
    return GraspRun(
        hand.name,
        scenario.name,
        controller,
        np.arange(1, n_steps + 1) * config.dt,
        scenario.commands,
        position=position,
        contact_force=contact,
        object_pos=object_pos,
        qpos=qpos,
        phases=dict(scenario.phases),
        **rec,
    )


def _phase(run: GraspRun, hand: HandSetup, name: str) -> dict[str, float]:
    """Contact fraction per part, per-finger and total mismatch, grip force over phase ``name``."""
    a, b = run.phases[name]
    touching = run.touching()[a:b]
    err = np.abs(run.joint_command[a:b] - run.actual[a:b])
    out: dict[str, float] = {}
    for i, part in enumerate(PARTS):
        out[f"contact_{part}"] = float(touching[:, i].mean())
    for finger, joints in hand.finger_joints.items():
        out[f"mismatch_{finger}"] = float(err[:, list(joints)].mean())
    early = [j for f in hand.stopped_early for j in hand.finger_joints[f]]
    out["mismatch_stopped_early"] = float(err[:, early].mean())
    out["mismatch_all"] = float(err.mean())
    out["grip_force"] = float(np.abs(run.actuator_force[a:b]).sum(axis=1).mean())
    return {f"{name}_{k}": v for k, v in out.items()}


def _first_contacts(run: GraspRun) -> dict[str, float]:
    touching = run.touching()
    return {
        f"first_contact_s_{p}": (
            float(run.time[np.argmax(touching[:, i])]) if touching[:, i].any() else np.nan
        )
        for i, p in enumerate(PARTS)
    }


def scenario_metrics(
    run: GraspRun, hand: HandSetup, scenario: SimScenario, reference: GraspRun | None = None
) -> dict[str, float]:
    """The metrics of one run (and, for pushes, its no-push reference run)."""
    name = scenario.name
    if name == "pinch_full":
        return _phase(run, hand, "pinch_hold") | _phase(run, hand, "full_hold") | _first_contacts(run)
    if name == "pull":
        out = _phase(run, hand, "hold")
        a, b = run.phases["pull"]
        before = run.object_pos[a - 1]
        disp = np.linalg.norm(run.object_pos[a:b] - before, axis=1)
        out["pull_displacement_m"] = float(disp[-1])
        out["pull_max_displacement_m"] = float(disp.max())
        out["held"] = float(disp.max() < 0.01)
        out["pull_contact_fingers"] = float(run.touching()[b - 1, : len(FINGERS)].sum())
        return out | _first_contacts(run)
    if name in ("push_along", "push_off"):
        if reference is None or scenario.direction is None:
            raise ValueError("push metrics need the reference run and the push direction")
        a, b = run.phases["push"]
        shift = (run.actual - reference.actual) @ scenario.direction
        pushed = float(shift[b - 1])
        t_after = run.time - run.time[b - 1]
        late = min(1.1, float(t_after[-1]))  # 0.9-1.1 s after the push, or the last 0.2 s if shorter
        window = (t_after >= late - 0.2) & (t_after <= late)
        frac = float(shift[window].mean() / pushed) if pushed != 0 else float("nan")
        key = "retained_fraction" if name == "push_along" else "residual_fraction"
        settle = np.flatnonzero(np.abs(shift[b:]) <= 0.1 * abs(pushed))
        return {
            key: frac,
            "pushed_displacement_rad": pushed,
            "return_time_s": float(settle[0] * (run.time[1] - run.time[0])) if settle.size else np.nan,
        }
    if name == "release":
        out = _phase(run, hand, "hold")
        a, b = run.phases["open"]
        dt = float(run.time[1] - run.time[0])
        touching = run.touching()[a:b]
        long_fingers = [PARTS.index(f) for f in FINGERS if f != "thumb"]
        thumb = [PARTS.index("thumb")]
        for key, cols in (("release_latency_s", long_fingers), ("thumb_release_latency_s", thumb)):
            free = np.flatnonzero(~touching[:, cols].any(axis=1))
            out[key] = float((free[0] + 1) * dt) if free.size else np.nan
        return out
    raise ValueError(f"scenario: expected one of {SCENARIOS}, got {name!r}")


def run_one(
    hand: HandSetup, name: str, controller: str, config: SimConfig
) -> tuple[GraspRun, dict[str, float], SimScenario]:
    """Build and run one scenario for one controller; (run, metrics, scenario)."""
    scenario = build_scenario(name, hand, config)
    run = run_scenario(hand, scenario, controller, config)
    reference = None
    if name in ("push_along", "push_off"):
        reference = run_scenario(hand, scenario, controller, config, apply_events=False)
    return run, scenario_metrics(run, hand, scenario, reference), scenario


def run_all(
    hand: HandSetup,
    config: SimConfig,
    scenarios: Sequence[str] = SCENARIOS,
    controllers: Sequence[str] = CONTROLLERS,
    keep_runs: bool = False,
    progress: ProgressFn | None = None,
) -> tuple[dict[str, Any], dict[tuple[str, str], GraspRun]]:
    """Every scenario for every controller: (JSON-shaped metrics, runs by (scenario, controller));
    ``progress(done, total, label)`` after each run (none by default)."""
    tick = ticker(progress, len(scenarios) * len(controllers))
    out: dict[str, dict[str, dict[str, float]]] = {}
    runs: dict[tuple[str, str], GraspRun] = {}
    for name in scenarios:
        out[name] = {}
        for ctrl in controllers:
            run, met, _ = run_one(hand, name, ctrl, config)
            out[name][ctrl] = met
            if keep_runs:
                runs[(name, ctrl)] = run
            tick(f"{name}/{ctrl}")
    header = {"hand": hand.name, **config.as_dict(), **dict(hand.info)}
    return {"config": header, "scenarios": out}, runs


# -- the MPL-like hand ---------------------------------------------------------------------


def mpl_cylinder(mass: float = 0.1, friction: float = 1.0) -> ObjectSpec:
    """The pull test's cylinder for the MPL-like hand: 34 mm across, 60 mm long, axis across the palm.

    Held out to the hand (``presented``) 30 mm above the palm, 78 mm from the wrist edge, where the
    "Power Grasp" closing wraps index, ring, little and thumb around it (found by sweeping
    placements with the object mounted and recording which parts touch it).
    """
    return ObjectSpec(
        "cylinder",
        (-0.005, 0.078, 0.030),
        (0.017, 0.030),
        mass=mass,
        friction=friction,
        euler_deg=(0.0, 90.0, 0.0),
        name="cylinder",
        presented=True,
    )


def _mpl_plant(
    objects: Sequence[ObjectSpec], *, noise_sd: float, feedback_delay: int, dt: float
) -> MujocoHand:
    return MujocoHand(objects=objects, noise_sd=noise_sd, feedback_delay=feedback_delay, dt=dt)


def mpl_setup(roc_path: str | os.PathLike[str]) -> HandSetup:
    """The MPL-like hand with the control space of :func:`~sshc.sim.synergies.mpl_pinch_synergy`
    read from ``roc_path`` (``mpl_gen3_roc.xml``)."""
    from sshc.sim.synergies import mpl_pinch_synergy
    from sshc.synergy.roc import read_roc_tables

    g = mpl_pinch_synergy(read_roc_tables(roc_path))
    palm_y = (0.0, 1.0, 0.0)  # the default palm pose is the world's: +y runs toward the fingertips
    return HandSetup(
        name="mpl",
        synergy=g,
        make_plant=_mpl_plant,
        objects={"slot": slot_object(), "cylinder": mpl_cylinder()},
        pull_direction=palm_y,
        finger_joints={f: tuple(range(4 * i, 4 * i + 4)) for i, f in enumerate(FINGERS)},
        info={"synergy": repr(g), "roc_file": os.fspath(roc_path)},
    )


def benchmark_real_time_factor(
    hand: HandSetup, config: SimConfig | None = None, scenario: str = "pinch_full", repeats: int = 2
) -> dict[str, float]:
    """Simulated seconds per wall-clock second of ``scenario`` on ``hand``, closed loop, per controller.

    Also ``"plant"``: the same commands replayed open loop through the plant alone. Prints one line
    per entry and returns the best of ``repeats`` runs each. Timing only; nothing asserts on it.
    """
    import time

    cfg = SimConfig() if config is None else config
    sc = build_scenario(scenario, hand, cfg)
    out: dict[str, float] = {}
    plant = hand.make_plant(sc.objects, noise_sd=cfg.noise_sd, feedback_delay=cfg.feedback_delay, dt=cfg.dt)
    for name in CONTROLLERS:
        best = np.inf
        for _ in range(repeats):
            start = time.perf_counter()
            run = run_scenario(hand, sc, name, cfg, plant=plant)
            best = min(best, time.perf_counter() - start)
        out[name] = float(run.time[-1] / best)
    commands = run.joint_command
    best = np.inf
    for _ in range(repeats):
        plant.reset(seed=cfg.seed, posture=commands[0])
        start = time.perf_counter()
        for q in commands:
            plant.step(q)
            plant.contact_forces()
        best = min(best, time.perf_counter() - start)
    out["plant"] = float(commands.shape[0] * cfg.dt / best)
    for name, factor in out.items():
        print(f"{hand.name} hand, {scenario}, {name}: {factor:.1f} x real time")
    return out
