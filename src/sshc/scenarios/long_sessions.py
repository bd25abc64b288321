"""Long sessions, batched: minutes of rest under noise, rest interrupted by pushes, grasp cycles.

A prosthesis is worn for hours and most of the time the user commands nothing. These scenarios
run B trials of one controller on one hand together (:class:`~sshc.controllers.sshc.BatchedSSHC`
on a :class:`~sshc.plants.batched.BatchedKinematicHand`, member ``b`` with its own seed) over
horizons of minutes, and record only what their metrics need (a long run at 50 Hz is too long to
keep whole):

- **rest** (:func:`rest_session`): zero command at the hold posture; the control-space position
  behind the output and the hand's joints once a second, and every push restart;
- **pushes at rest** (:func:`push_session`): the same with pushes along the manifold at random
  times (seeded; one per ``push_every_s`` slot), each held ``push_s`` seconds, and each the way
  that brings the hand back toward where the session began (pushes one way, as long as they
  are kept, would walk the hand into its joint limits); at the start, and wherever the hand is
  within half a push of it, the pushes alternate ways from one slot to the next;
- **grasp cycles** (:func:`grasp_session`): close onto an object held in the whole hand, keep
  closing for a hold time, open, rest; repeated with the release scenario's hold times.

Metrics (:func:`wander_metrics`, :func:`push_metrics`, :func:`cycle_metrics`) are per trial, and
:func:`tails` summarises a per-trial distribution (mean, RMS, p95, worst). A *false restart* is a
push restart with no push in progress (nor in the second after one ended).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

import numpy as np

from sshc._validate import BoolArray, FloatArray
from sshc.controllers.sshc import BatchedSSHC
from sshc.plants.batched import BatchedKinematicHand

__all__ = [
    "CYCLE_HOLD_TIMES",
    "CycleSpec",
    "PushSpec",
    "SessionRecord",
    "cycle_metrics",
    "grasp_session",
    "push_metrics",
    "push_session",
    "random_push_starts",
    "rest_session",
    "run_session",
    "tails",
    "wander_metrics",
]

DT = 0.02
#: Hold times of the grasp cycles, s (the release scenario's), each used twice.
CYCLE_HOLD_TIMES = (0.5, 1.0, 2.0, 4.0, 0.5, 1.0, 2.0, 4.0)
#: Rests between grasp cycles, s, in turn.
CYCLE_RESTS_S = (10.0, 20.0)
#: A restart this long after a push ended still belongs to it, s.
PUSH_GRACE_S = 1.0


class PushSpec(NamedTuple):
    """Pushes of B members: ``starts`` (B, K) steps, held ``length`` steps, ``direction`` (N,)
    unit joint-space, ``size`` its norm."""

    starts: np.ndarray
    length: int
    direction: FloatArray
    size: float


class CycleSpec(NamedTuple):
    """Grasp cycles: ``reversal`` (C,) steps at which each cycle's command turns to opening,
    ``rest`` (C, 2) the steps each following rest begins and ends, ``contact`` (N,) the object."""

    reversal: np.ndarray
    rest: np.ndarray
    contact: FloatArray


class SessionRecord(NamedTuple):
    """What a long session recorded for B members.

    Attributes
    ----------
    time : ndarray, shape (R,)
        Seconds at each record (every ``record_every`` steps, after the step).
    position : ndarray, shape (B, R, M)
        The control-space position behind the output.
    joints : ndarray, shape (B, R, N)
        The hand's actual joints.
    restarts : ndarray of bool, shape (B, T)
        Push restarts, every step.
    along : ndarray, shape (B, T), or None
        The actual joints along the push direction, every step (push sessions).
    watched : ndarray, shape (B, T, J), or None
        The actual ``watch`` joints, every step (grasp cycles).
    push_signs : ndarray, shape (B, K), or None
        The way each push went (+1: along ``direction``, -1: against it; push sessions).
    """

    time: FloatArray
    position: FloatArray
    joints: FloatArray
    restarts: BoolArray
    along: FloatArray | None
    watched: FloatArray | None
    push_signs: FloatArray | None = None


def run_session(
    controller: BatchedSSHC,
    plant: BatchedKinematicHand,
    start: FloatArray,
    commands: FloatArray,
    seeds: Sequence[Sequence[int]],
    *,
    pushes: PushSpec | None = None,
    contact: FloatArray | None = None,
    watch: Sequence[int] = (),
    record_every: int = 50,
) -> SessionRecord:
    """Run ``commands`` (T, M), shared by all members, from rest at ``start`` (M,).

    ``pushes`` hold each member's pushed joints at their position plus ``size * direction`` times
    the push's sign from each start for ``length`` steps (the sign brings the hand back toward
    ``G(start)``, or alternates with the slot where it is within half a push of it); ``contact``
    (N,) places an object (NaN: none); ``watch``
    joints are recorded every step.
    """
    b = len(seeds)
    if controller.size != b or plant.size != b:
        raise ValueError(f"seeds: {b} trials, but controller.size={controller.size}, plant.size={plant.size}")
    g = controller.synergy
    n_steps = commands.shape[0]
    feedback = plant.reset(seeds=seeds, posture=g(start), n_steps=n_steps)
    plant.set_object(contact)
    controller.reset(start)
    n_rec = n_steps // record_every
    position = np.empty((b, n_rec, g.n_controls))
    joints = np.empty((b, n_rec, g.n_joints))
    restarts = np.zeros((b, n_steps), dtype=bool)
    along = None if pushes is None else np.empty((b, n_steps))
    watch = list(watch)
    watched = np.empty((b, n_steps, len(watch))) if watch else None
    signs = None
    if pushes is not None:
        pushed = np.flatnonzero(np.abs(pushes.direction) > 1e-12)
        offsets = pushes.size * pushes.direction[pushed]
        begin = {int(k) for k in np.unique(pushes.starts)}
        end = {int(k) + pushes.length for k in np.unique(pushes.starts)}
        signs = np.zeros(pushes.starts.shape)
        home = np.asarray(g(start), dtype=np.float64) @ pushes.direction
        alternate = np.where(np.arange(pushes.starts.shape[1]) % 2 == 0, 1.0, -1.0)
    for k in range(n_steps):
        if pushes is not None:
            if k in end:
                plant.release(np.any(pushes.starts + pushes.length == k, axis=1))
            if k in begin:
                mask = np.any(pushes.starts == k, axis=1)
                slot = np.argmax(pushes.starts == k, axis=1)
                away = plant.actual @ pushes.direction - home
                sign = np.where(np.abs(away) > 0.5 * pushes.size, -np.sign(away), alternate[slot])
                assert signs is not None
                signs[mask, slot[mask]] = sign[mask]
                plant.hold(list(pushed), plant.actual[:, pushed] + sign[:, None] * offsets, mask)
        q = controller.step(feedback, np.broadcast_to(commands[k], (b, g.n_controls)))
        feedback = plant.step(q)
        step = controller.last_step
        if step is not None and "push_restarts" in step.diagnostics:
            restarts[:, k] = step.diagnostics["push_restarts"]
        actual = plant.actual
        if along is not None and pushes is not None:
            along[:, k] = actual @ pushes.direction
        if watched is not None:
            watched[:, k] = actual[:, watch]
        if (k + 1) % record_every == 0:
            r = (k + 1) // record_every - 1
            position[:, r] = controller.position
            joints[:, r] = actual
    time = (np.arange(n_rec) + 1) * record_every * DT
    return SessionRecord(time, position, joints, restarts, along, watched, signs)


def rest_session(minutes: float, n_controls: int) -> FloatArray:
    """Zero commands (T, M) for ``minutes``."""
    return np.zeros((round(minutes * 60.0 / DT), n_controls))


def random_push_starts(
    n_members: int, minutes: float, seed: int, *, every_s: float = 30.0, push_s: float = 1.0
) -> np.ndarray:
    """(B, K) push start steps: one per ``every_s`` slot, uniform in the slot's middle (at least
    5 s after its start and 5 s + ``push_s`` before its end), drawn from ``seed``."""
    rng = np.random.default_rng([seed, 8, n_members])
    slots = int(minutes * 60.0 // every_s)
    lo, hi = 5.0, every_s - 5.0 - push_s
    offset = rng.uniform(lo, hi, (n_members, slots))
    return np.round((np.arange(slots) * every_s + offset) / DT).astype(np.int64)


def push_session(starts: np.ndarray, direction: FloatArray, size: float, push_s: float = 1.0) -> PushSpec:
    """The pushes of :func:`run_session` from their start steps (B, K)."""
    return PushSpec(starts, round(push_s / DT), np.asarray(direction, dtype=np.float64), float(size))


def grasp_session(
    start: FloatArray,
    velocity: FloatArray,
    contact_s: float,
    contact: FloatArray,
    hold_times: Sequence[float] = CYCLE_HOLD_TIMES,
    rests: Sequence[float] = CYCLE_RESTS_S,
) -> tuple[FloatArray, CycleSpec]:
    """Commands (T, M) and the cycles' timing: from rest at ``start``, 0.5 s still, then for each
    hold time close at ``velocity`` (M,) for ``contact_s`` + the hold time (the object is met after
    ``contact_s``), open at ``-velocity`` for ``contact_s`` (back at ``start``: the stall restart
    brings the estimate back to the object at the reversal), and rest (``rests`` in turn)."""
    rows: list[FloatArray] = [np.zeros((round(0.5 / DT), start.shape[0]))]
    reversal, rest = [], []
    k = rows[0].shape[0]
    for i, hold in enumerate(hold_times):
        close, opening = round((contact_s + hold) / DT), round(contact_s / DT)
        still = round(rests[i % len(rests)] / DT)
        rows += [
            np.tile(velocity, (close, 1)),
            np.tile(-velocity, (opening, 1)),
            np.zeros((still, start.shape[0])),
        ]
        reversal.append(k + close)
        rest.append((k + close + opening, k + close + opening + still))
        k += close + opening + still
    return np.concatenate(rows), CycleSpec(np.array(reversal), np.array(rest), contact)


def tails(values: FloatArray | Sequence[float]) -> dict[str, float]:
    """``mean``, ``rms``, ``p95``, ``worst`` (largest) and ``n`` of a per-trial distribution
    (NaN entries, events that never happened, counted in ``missing`` and left out)."""
    v = np.asarray(values, dtype=np.float64).ravel()
    finite = v[np.isfinite(v)]
    if finite.size == 0:
        return {
            "mean": float("nan"),
            "rms": float("nan"),
            "p95": float("nan"),
            "worst": float("nan"),
            "n": float(v.size),
            "missing": float(v.size),
        }
    return {
        "mean": float(finite.mean()),
        "rms": float(np.sqrt(np.mean(finite**2))),
        "p95": float(np.percentile(finite, 95)),
        "worst": float(finite.max()),
        "n": float(v.size),
        "missing": float(v.size - finite.size),
    }


def wander_metrics(
    record: SessionRecord, start: FloatArray, start_joints: FloatArray, at_s: Sequence[float]
) -> dict[str, object]:
    """Per-trial wander at each time of ``at_s``: RMS over control coordinates of the position's
    distance from ``start`` (M,) (``wander``), and RMS over joints of the hand's distance from
    ``start_joints`` (N,) in its units (``joint_wander``); and the push restarts per 5 minutes
    (all false in a session without pushes)."""
    out: dict[str, object] = {}
    for t in at_s:
        r = int(np.argmin(np.abs(record.time - t)))
        w = np.sqrt(np.mean((record.position[:, r] - start) ** 2, axis=1))
        wj = np.sqrt(np.mean((record.joints[:, r] - start_joints) ** 2, axis=1))
        out[f"wander_{t:g}s"] = tails(w)
        out[f"joint_wander_{t:g}s"] = tails(wj)
    minutes = record.restarts.shape[1] * DT / 60.0
    per_5min = record.restarts.sum(axis=1) * 5.0 / minutes
    out["false_restarts_per_5min"] = tails(per_5min)
    out["trials_with_a_false_restart"] = float(np.mean(record.restarts.any(axis=1)))
    out["wander_curve"] = {
        "time_s": record.time.tolist(),
        "rms": np.sqrt(np.mean((record.position - start) ** 2, axis=(0, 2))).tolist(),
        "p95": np.percentile(np.sqrt(np.mean((record.position - start) ** 2, axis=2)), 95, axis=0).tolist(),
    }
    return out


def _window_mean(series: FloatArray, lo: np.ndarray, hi: np.ndarray) -> FloatArray:
    # Mean of series[b, lo[b]:hi[b]] for each member b (lo, hi: (B,) steps).
    csum = np.concatenate([np.zeros((series.shape[0], 1)), np.cumsum(series, axis=1)], axis=1)
    rows = np.arange(series.shape[0])
    return (csum[rows, hi] - csum[rows, lo]) / (hi - lo)


def push_metrics(record: SessionRecord, pushes: PushSpec) -> dict[str, object]:
    """Per push: detected (a push restart while the feedback showed it: the feedback is one sample
    late, so from the step after the push began to its release's step, inclusive, as the claims'
    ``along`` push counts it), and the fraction of it retained 1 s
    after it ended (the hand's mean along the push, the way it went, over 0.9-1.1 s after, less
    its mean over the 0.2 s before, over ``size``); per trial: false restarts per 5 minutes
    (restarts with no push held nor ended less than :data:`PUSH_GRACE_S` ago)."""
    assert record.along is not None
    b, n_steps = record.restarts.shape
    signs = np.ones(pushes.starts.shape) if record.push_signs is None else record.push_signs
    grace = round(PUSH_GRACE_S / DT)
    during = np.zeros((b, n_steps), dtype=bool)
    detected, retained = [], []
    for k in range(pushes.starts.shape[1]):
        s = pushes.starts[:, k]
        e = s + pushes.length
        steps = np.arange(n_steps)[None, :]
        during |= (steps >= s[:, None]) & (steps < (e + grace)[:, None])
        shown = (steps > s[:, None]) & (steps <= e[:, None])
        detected.append((record.restarts & shown).any(axis=1))
        before = _window_mean(record.along, s - round(0.2 / DT), s)
        after = _window_mean(record.along, e + round(0.9 / DT), e + round(1.1 / DT))
        retained.append(signs[:, k] * (after - before) / pushes.size)
    false = (record.restarts & ~during).sum(axis=1)
    minutes = n_steps * DT / 60.0
    det = np.stack(detected, axis=1)
    ret = np.stack(retained, axis=1)
    return {
        "pushes": float(det.size),
        "detected_fraction": float(det.mean()),
        "retained_fraction": tails(ret) | {"p5": float(np.percentile(ret, 5)), "min": float(ret.min())},
        "retained_when_detected": float(ret[det].mean()) if det.any() else float("nan"),
        "false_restarts_per_5min": tails(false * 5.0 / minutes),
    }


def cycle_metrics(record: SessionRecord, cycles: CycleSpec, released: FloatArray) -> dict[str, object]:
    """``released`` (B, T) True where the hand is off the object. Release latency of each cycle
    (from its reversal until the hand is first off the object; NaN if never), wander during each
    rest (RMS over control coordinates of the position's change from the first to the last second
    of the rest) and the push restarts per 5 minutes of rest (no push ever happens: all false)."""
    b = released.shape[0]
    latency = np.full((b, cycles.reversal.size), np.nan)
    for c, k in enumerate(cycles.reversal):
        later = released[:, k:]
        hit = later.any(axis=1)
        latency[hit, c] = np.argmax(later[hit], axis=1) * DT + DT
    every = (record.time[1] - record.time[0]) / DT if record.time.size > 1 else 1.0
    wander = []
    rest_steps = 0
    false = np.zeros(b)
    for lo, hi in cycles.rest:
        r0 = int(np.ceil((lo + 1.0 / DT) / every))  # a second into the rest
        r1 = int(hi // every) - 1
        if r1 > r0:
            wander.append(np.sqrt(np.mean((record.position[:, r1] - record.position[:, r0]) ** 2, axis=1)))
        false += record.restarts[:, lo:hi].sum(axis=1)
        rest_steps += hi - lo
    return {
        "release_latency_s": tails(latency),
        "rest_wander": tails(np.stack(wander, axis=1)) if wander else {},
        "false_restarts_per_5min_at_rest": tails(false * 5.0 / (rest_steps * DT / 60.0)),
    }
