"""Where a controller's push test sits against the bound: its detections and false alarms, measured.

Batched closed-loop runs on the paper's hand (:func:`~sshc.scenarios.batched.simulate_batched`):

- at rest (:func:`rest_scenario`: zero command at the push posture, no push), the test's events
  per minute: its false alarms;
- in the ``along`` scenario (paired with the same seeds' runs without the push), whether an event
  came while the feedback showed the push (one sample late: from the sample after it began to the
  release's, inclusive): its detections; and the retained fraction of every trial.

An event is the diagnostic a feature records in the controller's step (``push_restarts`` for
:class:`~sshc.features.push.PushRestart` and for the rest model's test,
:class:`~sshc.features.rest.RestHold`); :func:`with_threshold` rebuilds a controller with its
test's threshold changed, so that the threshold can be swept into the controller's own curve, and
:func:`with_push_restart` / :func:`with_rest_model` rebuild it with the displacement test at rest
in place of the rest model or the other way round (:mod:`sshc.controllers.variants`).
Works with any SSHC whose features report that event; it says so when none does.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike

from sshc._validate import FloatArray
from sshc.controllers.sshc import BatchedSSHC, SSHController
from sshc.controllers.variants import with_push_restart, with_rest_model, with_threshold
from sshc.plants.batched import BatchedKinematicHand
from sshc.plants.kinematic import paper_hand
from sshc.scenarios import paper
from sshc.scenarios.batched import simulate_batched
from sshc.scenarios.pushes import retained_metrics
from sshc.scenarios.reproduce import SCENARIO_IDS
from sshc.scenarios.simulate import Scenario
from sshc.scenarios.trials import trial_seeds

__all__ = [
    "EVENT",
    "PushTestRuns",
    "along_detections",
    "rest_false_alarms",
    "rest_scenario",
    "with_push_restart",
    "with_rest_model",
    "with_threshold",
]

#: The step diagnostic that marks the push test's restarts.
EVENT = "push_restarts"
#: Scenario id of the rests' streams (beside the reproduction's); the pushes use the reproduction's
#: ``along`` streams, so that their retained fractions are the reproduction's trials.
_REST_ID = 21


class PushTestRuns(NamedTuple):
    """Per-trial results of :func:`along_detections`: ``detected`` (B,) bool, ``retained`` (B,)."""

    detected: np.ndarray
    retained: FloatArray


def rest_scenario(duration_s: float = 60.0) -> Scenario:
    """Zero command for ``duration_s`` at the push posture :data:`~sshc.scenarios.paper.HALF_CLOSED`."""
    steps = round(duration_s / paper.DT)
    if steps < 1:
        raise ValueError(f"duration_s: must be at least one sample ({paper.DT} s), got {duration_s!r}")
    return Scenario("rest", np.zeros((steps, 2)), paper.HALF_CLOSED.copy(), dt=paper.DT)


class _Recorder:
    """A batched SSHC that records, after each step, which members had the event (B,)."""

    def __init__(self, inner: BatchedSSHC, event: str) -> None:
        self.inner = inner
        self.event = event
        self.size = inner.size
        self.synergy = inner.synergy
        self.events: list[np.ndarray] = []

    def reset(self, position: ArrayLike | None = None) -> None:
        self.inner.reset(position)
        self.events = []

    @property
    def position(self) -> FloatArray:
        return self.inner.position

    def step(self, feedback: ArrayLike, command: ArrayLike) -> FloatArray:
        out = self.inner.step(feedback, command)
        last = self.inner.last_step
        flags = None if last is None else last.diagnostics.get(self.event)
        self.events.append(
            np.zeros(self.size, dtype=bool) if flags is None else np.asarray(flags, dtype=bool)
        )
        return out

    def history(self) -> np.ndarray:
        """Events, (T, B)."""
        return np.array(self.events, dtype=bool).reshape(len(self.events), self.size)


def _check_reports(controller: SSHController, event: str) -> None:
    if event not in controller.summary():
        raise ValueError(
            f"controller: reports no {event!r} (features {list(controller.feature_names)}); "
            "its push test cannot be placed on the bound"
        )


def _run(
    controller: SSHController,
    noise_sd: float,
    scenario: Scenario,
    seeds: Sequence[Sequence[int]],
    pushed: ArrayLike | None,
    event: str,
) -> tuple[np.ndarray, list]:
    recorder = _Recorder(controller.batched_copies(len(seeds)), event)
    plant = BatchedKinematicHand(paper_hand(noise_sd=noise_sd), len(seeds))
    trajectories = simulate_batched(recorder, plant, scenario, seeds, pushed=pushed)  # type: ignore[arg-type]
    return recorder.history(), trajectories


def rest_false_alarms(
    controller: SSHController,
    noise_sd: float,
    *,
    trials: int,
    seed: int,
    duration_s: float = 60.0,
    event: str = EVENT,
) -> np.ndarray:
    """Events of each of ``trials`` rests of ``duration_s`` with no push, (B,) counts."""
    _check_reports(controller, event)
    seeds = trial_seeds(seed, _REST_ID, trials)
    history, _ = _run(controller, noise_sd, rest_scenario(duration_s), seeds, None, event)
    return history.sum(axis=0)


def along_detections(
    controller: SSHController, noise_sd: float, *, trials: int, seed: int, event: str = EVENT
) -> PushTestRuns:
    """The ``along`` push in ``trials`` paired runs: whether the test fired while the push held the
    hand, and the retained fraction (:func:`~sshc.scenarios.pushes.retained_metrics`)."""
    _check_reports(controller, event)
    scenario, direction = paper.along(), paper.push_direction_along()
    seeds = trial_seeds(seed, SCENARIO_IDS["along"], trials)
    mask = np.arange(2 * trials) < trials
    history, traj = _run(controller, noise_sd, scenario, [*seeds, *seeds], mask, event)
    push = scenario.pushes[0]
    start, stop = round(push.start / scenario.dt), round(push.stop / scenario.dt)
    # The feedback shows the push from the sample after it starts to the release's, inclusive.
    detected = np.asarray(history[start + 1 : stop + 1, :trials].any(axis=0))
    retained = np.array(
        [retained_metrics(traj[i], scenario, direction, traj[trials + i])["fraction"] for i in range(trials)]
    )
    return PushTestRuns(detected, retained)
