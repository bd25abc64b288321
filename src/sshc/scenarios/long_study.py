"""The long-session study: hands, controllers and noise levels for :mod:`sshc.scenarios.long_sessions`.

Controllers compared (:data:`LONG_CONTROLLERS`): ``sshc`` (the project's default controller, with
the rest model of :mod:`sshc.features.rest` at the study's threshold), ``sshc_push`` (the default
features with the displacement test at rest in place of the rest model,
:func:`~sshc.features.sets.push_features`: the default before the rest model), ``filter`` (the
paper's filter alone, ``features=()``).
Hands (:class:`StudyHand`): the paper's three-finger hand and the 20-joint hands of
:mod:`sshc.scenarios.hands`. Computation only: files and figures are the CLI's.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import asdict, dataclass
from functools import partial
from typing import Any, NamedTuple

import numpy as np

from sshc._validate import FloatArray, as_nonnegative_int
from sshc.controllers.sshc import BatchedSSHC, SSHController, describe_features
from sshc.estimation.defaults import default_params
from sshc.features.rest import RestHold
from sshc.features.sets import push_features, rest_features
from sshc.plants.batched import BatchedKinematicHand
from sshc.plants.kinematic import KinematicHand, paper_hand
from sshc.scenarios import hands, paper
from sshc.scenarios.hands import HandTask
from sshc.scenarios.long_sessions import (
    SessionRecord,
    cycle_metrics,
    grasp_session,
    push_metrics,
    push_session,
    random_push_starts,
    rest_session,
    run_session,
    tails,
    wander_metrics,
)
from sshc.scenarios.simulate import Trajectory
from sshc.scenarios.trials import run_paired_push_trials, run_trials, trial_seeds
from sshc.synergy.linear import paper_synergy

__all__ = [
    "LONG_CONTROLLERS",
    "PAPER_UNITS_PER_RAD",
    "LongSessionConfig",
    "StudyHand",
    "claim_metrics",
    "long_controller",
    "paper_study_hand",
    "run_long_sessions",
    "task_study_hand",
]

LONG_CONTROLLERS = ("sshc", "sshc_push", "filter")
#: The paper's finger range [-1, 1] read as a finger's flexion range of pi/2 rad: encoder noise of
#: ``sd`` rad is ``sd * PAPER_UNITS_PER_RAD`` in the paper's units.
PAPER_UNITS_PER_RAD = 2.0 / (np.pi / 2.0)


class StudyHand(NamedTuple):
    """A hand for the study: its map, plant factory, points, push and release measure."""

    name: str
    synergy: Any
    plant: Callable[[float], KinematicHand]
    hold: FloatArray
    open: FloatArray
    push_direction: FloatArray
    push_size: float
    grasp_velocity: FloatArray
    contact_s: float
    release_contact: FloatArray
    released: Callable[[FloatArray], np.ndarray]
    along: Any
    release: Callable[[float], Any]
    release_latency: Callable[[Trajectory, float], float]


def paper_study_hand() -> StudyHand:
    """The paper's hand: the hold posture, the along push, the slot object, index 0.05 off it."""
    g = paper_synergy()
    index_off = float(paper.OBJECT_LIMITS[1]) + 0.05
    return StudyHand(
        "paper",
        g,
        lambda sd: paper_hand(noise_sd=sd),
        paper.HALF_CLOSED.copy(),
        np.zeros(2),
        paper.push_direction_along(),
        paper.PUSH_SIZE,
        np.array([0.5, 0.0]),
        0.9 / 0.5,
        paper.OBJECT_LIMITS.copy(),
        lambda actual: actual[..., 1] >= index_off,
        paper.along(),
        paper.release,
        lambda traj, hold: paper.release_latency(traj, hold),
    )


def task_study_hand(task: HandTask) -> StudyHand:
    """A 20-joint hand: its hold posture, the along push, the release object and opening measure."""

    def released(actual: FloatArray) -> np.ndarray:
        flat = actual.reshape(-1, actual.shape[-1])
        empty = np.empty((0, 0))
        opening = hands.release_opening(Trajectory(empty, empty, empty, flat, empty, empty), task)
        return opening.reshape(actual.shape[:-1]) >= 1.0

    return StudyHand(
        task.hand,
        task.synergy,
        lambda sd: task.plant(noise_sd=sd),
        task.hold_position.copy(),
        task.open_position.copy(),
        hands.along_direction(task),
        hands.PUSH_SIZE,
        hands.CLOSING_RATE * task.path_velocity,
        task.release_fraction / hands.CLOSING_RATE,
        task.release_contact,
        released,
        hands.along(task),
        partial(hands.release, task),
        lambda traj, hold: hands.release_latency(traj, task, hold),
    )


@dataclass(frozen=True)
class LongSessionConfig:
    """Settings of one study; all go into ``metrics.json``.

    ``rest_minutes``: the rest sessions' lengths (none: no rest session); ``push_minutes``: the
    pushed session's (one push per 30 s); ``trials``: members per session (and trials per claim
    scenario); ``rest_threshold``: the rest model's push-test threshold (``sshc``).
    """

    seed: int = 0
    trials: int = 100
    rest_minutes: tuple[float, ...] = (5.0, 30.0)
    push_minutes: float = 5.0
    cycles: int = 8
    rest_threshold: float = RestHold().threshold

    def __post_init__(self) -> None:
        RestHold(threshold=self.rest_threshold)  # checks it
        as_nonnegative_int("seed", self.seed)
        if as_nonnegative_int("trials", self.trials) < 1:
            raise ValueError("trials: must be >= 1")
        if any(not (np.isfinite(m) and m > 0) for m in self.rest_minutes):
            raise ValueError(f"rest_minutes: must be positive numbers, got {self.rest_minutes!r}")
        if not (np.isfinite(self.push_minutes) and self.push_minutes >= 0.5):
            raise ValueError(f"push_minutes: must be at least 0.5, got {self.push_minutes!r}")
        if as_nonnegative_int("cycles", self.cycles) < 1:
            raise ValueError("cycles: must be >= 1")

    def rest_hold(self) -> RestHold:
        """The rest model of ``sshc``."""
        return RestHold(threshold=self.rest_threshold)

    def as_dict(self) -> dict[str, object]:
        out = asdict(self)
        g = paper_synergy()
        out["features"] = {
            name: describe_features(long_controller(name, g, 0.3, rest=self.rest_hold()).features)
            for name in LONG_CONTROLLERS
        }
        return out


def long_controller(
    name: str, synergy: Any, variance: float, size: int = 1, *, rest: RestHold | None = None
) -> BatchedSSHC:
    """The study's controller ``name`` (:data:`LONG_CONTROLLERS`), ``size`` members; ``rest``: the
    rest model of ``sshc`` (its defaults if None)."""
    params = default_params(synergy, feedback_variance=variance)
    if name == "sshc":
        return BatchedSSHC(params, size, features=rest_features(rest))
    if name == "sshc_push":
        return BatchedSSHC(params, size, features=push_features())
    if name == "sshc_rest":
        raise ValueError(
            "controller: 'sshc_rest' is now the default, 'sshc' (the rest model); the displacement "
            "test at rest, the default before it, is 'sshc_push'"
        )
    if name == "filter":
        return BatchedSSHC(params, size, features=())
    raise ValueError(f"controller: expected one of {LONG_CONTROLLERS}, got {name!r}")


def _seeds(config: LongSessionConfig, scenario: int, variant: int = 0) -> list[list[int]]:
    return trial_seeds(config.seed, 100 + scenario, config.trials, variant)


def _single(ctl: BatchedSSHC) -> SSHController:
    return SSHController(ctl.params[0], features=ctl.features)


def rest_metrics(
    hand: StudyHand, controller: str, sd: float, minutes: float, config: LongSessionConfig
) -> tuple[dict[str, object], SessionRecord]:
    """Wander and false restarts over ``minutes`` of rest at the hold posture."""
    ctl = long_controller(controller, hand.synergy, sd**2, config.trials, rest=config.rest_hold())
    plant = BatchedKinematicHand(hand.plant(sd), config.trials)
    commands = rest_session(minutes, hand.hold.shape[0])
    record = run_session(ctl, plant, hand.hold, commands, _seeds(config, 1, round(minutes * 60)))
    # The hand starts at the hold posture within its joint limits (the MPL's holds some beyond).
    start_joints = hand.plant(sd).joint_range.clip(np.asarray(hand.synergy(hand.hold), dtype=np.float64))
    at = sorted({t for t in (60.0, 120.0, 300.0, 600.0) if t < minutes * 60.0} | {minutes * 60.0})
    return wander_metrics(record, hand.hold, start_joints, at), record


def pushed_rest_metrics(
    hand: StudyHand, controller: str, sd: float, config: LongSessionConfig
) -> dict[str, object]:
    """Rest interrupted by along pushes of 1 s at random times (one per 30 s)."""
    ctl = long_controller(controller, hand.synergy, sd**2, config.trials, rest=config.rest_hold())
    plant = BatchedKinematicHand(hand.plant(sd), config.trials)
    starts = random_push_starts(config.trials, config.push_minutes, config.seed)
    pushes = push_session(starts, hand.push_direction, hand.push_size)
    commands = rest_session(config.push_minutes, hand.hold.shape[0])
    record = run_session(ctl, plant, hand.hold, commands, _seeds(config, 2), pushes=pushes)
    return push_metrics(record, pushes)


def session_metrics(
    hand: StudyHand, controller: str, sd: float, config: LongSessionConfig
) -> dict[str, object]:
    """Grasp cycles: close on the object, keep closing for a hold time, open, rest; repeated."""
    ctl = long_controller(controller, hand.synergy, sd**2, config.trials, rest=config.rest_hold())
    plant = BatchedKinematicHand(hand.plant(sd), config.trials)
    holds = tuple((paper.RELEASE_HOLD_TIMES * (config.cycles // 4 + 1))[: config.cycles])
    # The cycles rest half way to the object (the open end may hold joints at their limits).
    start = hand.open + 0.5 * hand.contact_s * hand.grasp_velocity
    approach = 0.5 * hand.contact_s
    commands, cycles = grasp_session(start, hand.grasp_velocity, approach, hand.release_contact, holds)
    record = run_session(
        ctl,
        plant,
        start,
        commands,
        _seeds(config, 3),
        contact=hand.release_contact,
        watch=range(hand.synergy.n_joints),
    )
    assert record.watched is not None
    out = cycle_metrics(record, cycles, hand.released(record.watched))
    return out | {"minutes": commands.shape[0] * paper.DT / 60.0, "hold_times_s": list(holds)}


def claim_metrics(
    hand: StudyHand, controller: str, sd: float, config: LongSessionConfig
) -> dict[str, object]:
    """The along push (paired, retained fraction) and the release at every hold time (latency),
    as per-trial distributions over ``config.trials`` trials."""
    ctl = _single(long_controller(controller, hand.synergy, sd**2, rest=config.rest_hold()))
    plant = hand.plant(sd)
    along = run_paired_push_trials(ctl, plant, hand.along, hand.push_direction, _seeds(config, 4))
    fraction = np.array([r["fraction"] for r in along])
    out: dict[str, object] = {
        "along_retained": tails(fraction)
        | {"p5": float(np.percentile(fraction, 5)), "min": float(fraction.min())}
    }
    latencies = []
    for i, hold in enumerate(paper.RELEASE_HOLD_TIMES):
        metric = partial(_latency, hand=hand, hold=hold)
        rows = run_trials(ctl, plant, hand.release(hold), metric, _seeds(config, 5, i))
        lat = np.array([r["latency_s"] for r in rows])
        out[f"release_latency_T{hold:g}"] = tails(lat)
        latencies.append(lat)
    out["release_latency_all"] = tails(np.concatenate(latencies))
    return out


def _latency(traj: Trajectory, hand: StudyHand, hold: float) -> dict[str, float]:
    return {"latency_s": hand.release_latency(traj, hold)}


def run_long_sessions(
    config: LongSessionConfig,
    hand: StudyHand,
    noise_sds: tuple[float, ...],
    *,
    controllers: tuple[str, ...] = LONG_CONTROLLERS,
    sessions: bool = True,
    claims: bool = True,
    progress: Callable[[str], None] | None = None,
) -> dict[str, Any]:
    """Everything for one hand: per noise sd, per controller, the rest sessions, the pushed rest,
    the grasp cycles (``sessions``) and the claims (``claims``). Returns ``{sd: {controller: {...}}}`` and the
    wander curves of the longest rest (``curves``)."""
    say = progress or (lambda _: None)
    out: dict[str, Any] = {}
    for sd in noise_sds:
        row: dict[str, Any] = {}
        for name in controllers:
            entry: dict[str, Any] = {}
            for minutes in config.rest_minutes:
                metrics, _ = rest_metrics(hand, name, sd, minutes, config)
                entry[f"rest_{minutes:g}min"] = metrics
                say(f"{hand.name} sd={sd:g} {name} rest {minutes:g} min")
            if sessions:
                entry["pushed_rest"] = pushed_rest_metrics(hand, name, sd, config)
                say(f"{hand.name} sd={sd:g} {name} pushed rest")
                entry["grasp_cycles"] = session_metrics(hand, name, sd, config)
                say(f"{hand.name} sd={sd:g} {name} grasp cycles")
            if claims:
                entry["claims"] = claim_metrics(hand, name, sd, config)
                say(f"{hand.name} sd={sd:g} {name} claims")
            row[name] = entry
        out[f"{sd:g}"] = row
    return out
