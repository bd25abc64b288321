"""Where did the hand stop? Per-coordinate stall posteriors, and a restart when the command reverses.

The SSHC's velocity slots follow the command (Eq. 7-9) while an object stops the hand, so when the
user keeps closing on a grasped object its position estimate runs on past the contact, up to the
edge of the control box. When the user then reverses, the hand does not move until the estimate
has come back to the object: the release is late by the time that takes.

This module keeps, for each control coordinate ``i`` (each synergy) while the command moves it one
way, the posterior of the point ``c`` at which the hand's motion along it stopped:

- the *free course* ``f_k`` is where the hand would be if nothing stopped it: the integral of the
  command (clipped to the control box) since the coordinate began to move, ``delay`` samples late
  (the servo's delay, ``d_c``);
- the *evidence* at each step is the coordinate as the joint feedback places it, the weighted
  least-squares position of :mod:`sshc.estimation.manifold` with all coordinates estimated
  together (``m_k = z_i``, of variance ``[(J^T R_f^-1 J)^+]_ii``). Holding the other coordinates
  at the estimate instead would bias it: a finger stopped by the object, which the filter explains
  only slowly by another coordinate, would read as this coordinate stopping early;
- under the hypothesis "stopped at ``c``" the hand's coordinate is ``min(f_k, c)`` (``max`` when
  moving down), so each step adds ``-(m_k - min(f_k, c))^2 / (2 var)`` to the log-likelihood of
  every ``c`` on a grid over the box ahead of the start (uniform prior).

Free motion leaves the posterior flat ahead of the hand; a stall piles it up at the contact.
When the command along the coordinate turns the other way, the estimate's coordinate is moved back
to the posterior's ``restart_quantile`` (0.2 by default) if it had run past it and past the
posterior's median, and the track ends. Restarting below the median weighs a late release as
worse than an early one: from the 0.2 quantile the hand starts opening at once in eight trials of
ten, and a release later than 0.25 s needs the contact to lie beyond the restart point by the
distance the opening covers in that time. Asking for the median as well keeps a reversal in free
motion (the posterior piled up just behind the hand) from restarting as often as the quantile
alone would. Nothing else changes: without a reversal the filter runs exactly as without this
module. This is what :class:`~sshc.scenarios.bayes_observer.BayesContactObserver` does with the
object model given; here nothing about the object is known, only that a stall stops a coordinate.

All functions are pure and batch-first: ``B`` members (1 for a single controller), ``M`` control
coordinates, ``N`` joints, ``S_i`` grid points of coordinate ``i``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import NDArray

from sshc._validate import BoolArray, FloatArray
from sshc.estimation.plan import FilterPlan
from sshc.features.base import Step, clip
from sshc.features.evidence import FeedbackPositions, evidence_from
from sshc.synergy.base import Box

__all__ = [
    "StallRestart",
    "StallState",
    "StallTracks",
    "advance_tracks",
    "condition_tracks",
    "initial_tracks",
    "restart_on_reversal",
    "restarted_state",
    "settled_tracks",
    "stall_grids",
    "stall_quantile",
]

#: Evidence samples gathered before they are added to the posteriors in one pass (the sum is
#: formed in the same order, so the posteriors are the same bits as adding them one by one).
PENDING = 32


@dataclass(frozen=True)
class StallRestart:
    """Settings of the stall posterior and the restart on reversal.

    Parameters
    ----------
    restart_quantile : float
        Posterior quantile, counted from where the motion began, that the estimate restarts from
        when the command reverses (if it had run past it and past the median); in (0, 1).
    grid_step : float
        Spacing of the contact grid, control-space units.
    """

    restart_quantile: float = 0.2
    grid_step: float = 0.002
    name = "stall_restart"

    def __post_init__(self) -> None:
        for name in ("restart_quantile", "grid_step"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
                raise ValueError(f"{name}: expected a real number, got {value!r}")
        if not 0.0 < self.restart_quantile < 1.0:
            raise ValueError(f"restart_quantile: must lie in (0, 1), got {self.restart_quantile!r}")
        if not (np.isfinite(self.grid_step) and self.grid_step > 0.0):
            raise ValueError(f"grid_step: must be a finite number > 0, got {self.grid_step!r}")

    def start(self, plan: FilterPlan, positions: FloatArray) -> StallState:
        """No track yet; one contact grid per coordinate over the control box."""
        grids = stall_grids(plan.synergy.control_box, self.grid_step)
        # The stall's free course runs d_c samples late: the servo's delay.
        size = positions.shape[0]
        return StallState(
            grids, initial_tracks(grids, size, plan.params[0].d_c), np.zeros(size, dtype=np.int64)
        )

    def restart(self, state: StallState, step: Step) -> StallState:
        """Condition the tracks on this step's evidence; restart where a command reverses."""
        if not state.active:  # no track: no evidence to gather, nothing can reverse
            return state
        m = step.plan.n_controls
        if step.plan.affine is None and not step.has_evidence:
            # Linearising a map that is not affine costs more than the evidence's other numbers:
            # the samples are located together when the posteriors are formed.
            x = step.state.x
            later = Unlocated(
                step.plan,
                np.ascontiguousarray(x[:, :m]),
                step.state.group_param[step.state.group],
                step.feedback.copy(),
                step.evidence_rows(),
            )
            tracks = _gathered(state.grids, state.tracks, later)
        else:
            tracks = _gathered(state.grids, state.tracks, step.evidence())
        x = step.state.x
        command = (
            step.command if step.command_finite else np.where(np.isfinite(step.command), step.command, 0.0)
        )
        if not _reverses(tracks.direction, command):
            return state._replace(tracks=tracks)
        tracks, moved, which = restart_on_reversal(self, state.grids, tracks, x[:, :m], command)
        active = bool(tracks.direction.any())
        if which.any():
            x, commands = restarted_state(step.plan, x, step.state.commands, moved, which)
            step.state = step.state._replace(x=x, commands=commands)
            step.diagnostics["stall_restarts"] = which.any(axis=1)
            return state._replace(tracks=tracks, restarts=state.restarts + which.any(axis=1), active=active)
        return state._replace(tracks=tracks, active=active)

    @staticmethod
    def settled(state: StallState) -> StallState:
        """The state with every gathered evidence sample added to the posteriors."""
        return state._replace(tracks=settled_tracks(state.grids, state.tracks))

    @staticmethod
    def summary(state: StallState) -> dict[str, float]:
        """``stall_restarts``: how many reversals restarted an estimate, summed over members."""
        return {"stall_restarts": float(state.restarts.sum())}

    def after(self, state: StallState, step: Step) -> StallState:
        """Begin tracks where the command starts a coordinate moving; move the free courses on."""
        assert step.start_positions is not None
        command = (
            step.command if step.command_finite else np.where(np.isfinite(step.command), step.command, 0.0)
        )
        if not state.active and _at_rest(command):
            # No track and none beginning: the free courses matter only to tracks, and a track
            # that begins sets its own, so advancing them would change nothing that is read.
            return state
        box = step.plan.control_box
        tracks = advance_tracks(state.grids, state.tracks, step.start_positions, command, box, step.plan.dt)
        if tracks.direction is state.tracks.direction:  # no track began
            return state._replace(tracks=tracks)
        return state._replace(tracks=tracks, active=bool(tracks.direction.any()))


def _at_rest(command: FloatArray) -> bool:
    """Whether every command component is zero."""
    if command.shape[0] == 1:
        return not any(c != 0.0 for c in command[0].tolist())
    return not bool(np.any(command != 0.0))


def _reverses(direction: FloatArray, command: FloatArray) -> bool:
    """Whether the command turns some tracked coordinate the other way (``direction * command < 0``)."""
    if direction.shape[0] == 1:  # one member: the same products on Python floats
        return any(d * c < 0.0 for d, c in zip(direction[0].tolist(), command[0].tolist(), strict=True))
    return bool(np.any(direction * command < 0.0))


class Unlocated(NamedTuple):
    """A feedback sample whose positions are still to be found
    (:func:`~sshc.features.evidence.evidence_from`'s arguments for its B members)."""

    plan: FilterPlan
    p: FloatArray
    params: NDArray[np.intp]
    feedback: FloatArray
    valid: BoolArray | None


def _located(pending: tuple[tuple[Any, ...], ...]) -> tuple[tuple[FloatArray, FloatArray, FloatArray], ...]:
    """The pending samples with every :class:`Unlocated` one located, all of them in one call."""
    later = [k for k, sample in enumerate(pending) if isinstance(sample[1], Unlocated)]
    if not later:
        return pending
    samples = [pending[k][1] for k in later]
    b = samples[0].p.shape[0]
    plan = samples[0].plan
    valid = None
    if any(s.valid is not None for s in samples):
        every = np.ones(samples[0].feedback.shape, dtype=bool)
        valid = np.concatenate([every if s.valid is None else s.valid for s in samples])
    located = evidence_from(
        plan,
        np.concatenate([s.p for s in samples]),
        np.concatenate([s.params for s in samples]),
        np.concatenate([s.feedback for s in samples]),
        valid,
    )
    out = list(pending)
    for i, k in enumerate(later):
        rows = slice(i * b, (i + 1) * b)
        out[k] = (pending[k][0], located.positions[rows], located.covariance[rows])
    return tuple(out)


class StallTracks(NamedTuple):
    """The stall posteriors of B members.

    Attributes
    ----------
    direction : ndarray, shape (B, M)
        +1 or -1 while the command moves a coordinate up or down, 0 when it has no track.
    start : ndarray, shape (B, M)
        The coordinate where its track began.
    free : ndarray, shape (B, D + 1, M)
        The free course of the last ``D + 1`` samples, oldest first: ``free[:, 0]`` is ``f_k``.
    log_likelihood : tuple of M ndarrays, shape (B, S_i)
        Unnormalised log-posterior of the contact on coordinate i's grid (``-inf`` behind the start),
        without the evidence still ``pending`` (:func:`settled_tracks` adds it).
    pending : tuple of (free (B, M), positions (B, M), covariance (B, M, M))
        Evidence samples gathered since the posteriors were last formed, oldest first: each its
        free course ``f_k`` and the feedback's positions and covariance, or ``(f_k, Unlocated)``
        for a sample to be located when the posteriors are formed.
    """

    direction: FloatArray
    start: FloatArray
    free: FloatArray
    log_likelihood: tuple[FloatArray, ...]
    pending: tuple[tuple[Any, ...], ...] = ()


def stall_grids(box: Box, step: float) -> tuple[FloatArray, ...]:
    """One grid per coordinate over the control box, spacing ``step``, both edges included."""
    if not (np.all(np.isfinite(box.lower)) and np.all(np.isfinite(box.upper))):
        raise ValueError("stall restart: needs a finite control box (the contact grid spans it)")
    grids = []
    for lo, hi in zip(box.lower, box.upper, strict=True):
        n = max(int(np.ceil((hi - lo) / step)), 1) + 1
        grids.append(np.linspace(lo, hi, n))
    return tuple(grids)


def initial_tracks(grids: tuple[FloatArray, ...], size: int, delay: int) -> StallTracks:
    """B members with no track, free courses of ``delay + 1`` samples."""
    m = len(grids)
    return StallTracks(
        direction=np.zeros((size, m)),
        start=np.zeros((size, m)),
        free=np.zeros((size, delay + 1, m)),
        log_likelihood=tuple(np.zeros((size, g.size)) for g in grids),
    )


def condition_tracks(
    grids: tuple[FloatArray, ...], tracks: StallTracks, located: FeedbackPositions
) -> StallTracks:
    """Add one feedback sample's evidence (:func:`~sshc.features.evidence.feedback_evidence`)
    to every active track: gathered in ``pending``, added to the posteriors every
    :data:`PENDING` samples or when :func:`settled_tracks` asks."""
    if not tracks.direction.any():
        return tracks
    return _gathered(grids, tracks, located)


def _gathered(
    grids: tuple[FloatArray, ...], tracks: StallTracks, located: FeedbackPositions | Unlocated
) -> StallTracks:
    sample: tuple[Any, ...]
    if isinstance(located, Unlocated):
        sample = (tracks.free[:, 0], located)
    else:
        sample = (tracks.free[:, 0], located.positions, located.covariance)
    tracks = tracks._replace(pending=(*tracks.pending, sample))
    return settled_tracks(grids, tracks) if len(tracks.pending) >= PENDING else tracks


def settled_tracks(grids: tuple[FloatArray, ...], tracks: StallTracks) -> StallTracks:
    """The tracks with their pending evidence added to the posteriors, one sample after another.

    Under the hypothesis "stopped at c" sample k adds ``-(m_k - min(f_k, c))^2 / (2 var_k)``
    (``max`` moving down) to the log-likelihood of c, on the active members of every coordinate
    some joint feels. The directions are those of the whole pending run (they change only after
    the tracks have been settled)."""
    if not tracks.pending:
        return tracks
    pending = _located(tracks.pending)
    free = np.stack([sample[0] for sample in pending])  # (K, B, M)
    positions = np.stack([sample[1] for sample in pending])
    variance = np.einsum("kbmm->kbm", np.stack([sample[2] for sample in pending]))
    felt = variance > 0.0  # a coordinate no joint feels gathers nothing
    precision = np.where(felt, 1.0 / np.where(felt, variance, 1.0), 0.0)
    out = list(tracks.log_likelihood)
    for i, grid in enumerate(grids):
        direction = tracks.direction[:, i]
        active = (direction != 0.0)[None, :] & felt[:, :, i]  # (K, B)
        if not active.any():
            continue
        up = direction > 0.0
        f = free[:, :, i, None]
        moving = direction != 0.0  # the rows whose values count (the others add 0)
        if up[moving].all():
            predicted = np.minimum(f, grid)  # (K, B, S)
        elif not up[moving].any():
            predicted = np.maximum(f, grid)
        else:
            predicted = np.where(up[None, :, None], np.minimum(f, grid), np.maximum(f, grid))
        term = -0.5 * precision[:, :, i, None] * (positions[:, :, i, None] - predicted) ** 2
        if not active.all():
            term = np.where(active[:, :, None], term, 0.0)
        # One sample after another: a sum over the leading axis adds its rows in order.
        out[i] = np.add.reduce(np.concatenate([out[i][None], term]), axis=0)
    return tracks._replace(log_likelihood=tuple(out), pending=())


def stall_quantile(
    grid: FloatArray, log_likelihood: FloatArray, direction: FloatArray, q: float
) -> FloatArray:
    """The posterior's ``q`` quantile on ``grid`` for each member, (B,), counted from the start of
    the motion (from below when moving up, from above when moving down)."""
    w = np.exp(log_likelihood - log_likelihood.max(axis=1, keepdims=True))
    up = direction > 0.0
    ordered = np.where(up[:, None], w, w[:, ::-1])
    cdf = np.cumsum(ordered, axis=1) / ordered.sum(axis=1, keepdims=True)
    index = np.minimum((cdf < q).sum(axis=1), grid.size - 1)
    return np.where(up, grid[index], grid[::-1][index])


def restart_on_reversal(
    settings: StallRestart,
    grids: tuple[FloatArray, ...],
    tracks: StallTracks,
    p: FloatArray,
    command: FloatArray,
) -> tuple[StallTracks, FloatArray, BoolArray]:
    """End the tracks whose command turned the other way; move ``p`` (B, M) back to the restart
    quantile where it had run past it. Returns the new tracks, the positions and which (B, M)
    coordinates were moved."""
    reversing = tracks.direction * command < 0.0
    moved = np.zeros(p.shape, dtype=bool)
    if not reversing.any():
        return tracks, p, moved
    tracks = settled_tracks(grids, tracks)
    p = p.copy()
    for i, grid in enumerate(grids):
        rows = reversing[:, i]
        if not rows.any():
            continue
        direction = tracks.direction[:, i]
        s = stall_quantile(grid, tracks.log_likelihood[i], direction, settings.restart_quantile)
        # The estimate has run past the stall if it is past the median (and past the restart point).
        median = (
            s
            if settings.restart_quantile == 0.5
            else stall_quantile(grid, tracks.log_likelihood[i], direction, 0.5)
        )
        past = rows & (direction * (p[:, i] - s) > 0.0) & (direction * (p[:, i] - median) > 0.0)
        p[:, i] = np.where(past, s, p[:, i])
        moved[:, i] = past
    return tracks._replace(direction=np.where(reversing, 0.0, tracks.direction)), p, moved


def restarted_state(
    plan: FilterPlan, x: FloatArray, commands: FloatArray, p: FloatArray, which: BoolArray
) -> tuple[FloatArray, FloatArray]:
    """The filter state (B, n) and command windows (B, L, M) restarted where ``which`` (B, M):
    the position from ``p`` (B, M), and, since the stall says the hand did not move, that
    coordinate's velocity slots and the commands that measured them set to 0 (the reversing
    command, appended by the next step, measures the newest slot)."""
    m = plan.n_controls
    x = x.copy()
    x[:, :m] = np.where(which, p, x[:, :m])
    slots = x[:, m:].reshape(x.shape[0], plan.n_slots, m)
    x[:, m:] = np.where(which[:, None, :], 0.0, slots).reshape(x.shape[0], -1)
    commands = np.where(which[:, None, :], 0.0, commands)
    return x, commands


def advance_tracks(
    grids: tuple[FloatArray, ...],
    tracks: StallTracks,
    p: FloatArray,
    command: FloatArray,
    box: Box,
    dt: float,
) -> StallTracks:
    """Begin a track for every coordinate the command starts to move (at ``p`` (B, M)), and move
    every free course on by this step's command (clipped to the box)."""
    if tracks.direction.shape[0] == 1:  # one member: the same tests on Python floats
        d, c = tracks.direction[0].tolist(), command[0].tolist()
        any_starting = any(di == 0.0 and ci != 0.0 for di, ci in zip(d, c, strict=True))
        all_moving = all(di != 0.0 for di in d)
    else:
        any_starting = bool(np.any((tracks.direction == 0.0) & (command != 0.0)))
        all_moving = bool(np.all(tracks.direction != 0.0))
    if not any_starting:  # the same as below with nothing starting
        newest = clip(box, tracks.free[:, -1] + command * dt)
        if not all_moving:
            newest = np.where(tracks.direction != 0.0, newest, tracks.free[:, -1])
        free = np.concatenate([tracks.free[:, 1:], newest[:, None, :]], axis=1)
        return tracks._replace(free=free)
    starting = (tracks.direction == 0.0) & (command != 0.0)
    tracks = settled_tracks(grids, tracks)
    direction = np.where(starting, np.sign(command), tracks.direction)
    start = np.where(starting, p, tracks.start)
    free = np.where(starting[:, None, :], p[:, None, :], tracks.free)
    out = list(tracks.log_likelihood)
    for i, grid in enumerate(grids):
        rows = starting[:, i]
        if rows.any():
            # Uniform prior over the grid ahead of the start (half a step of slack behind it).
            ahead = direction[rows, i, None] * (grid - p[rows, i, None]) >= -0.5 * (grid[1] - grid[0])
            out[i] = out[i].copy()
            out[i][rows] = np.where(ahead, 0.0, -np.inf)
    moving = direction != 0.0
    newest = box.clip(free[:, -1] + command * dt)
    newest = np.where(moving, newest, free[:, -1])
    free = np.concatenate([free[:, 1:], newest[:, None, :]], axis=1)
    return StallTracks(direction, start, free, tuple(out), ())


class StallState(NamedTuple):
    """The feature's state: the contact grids (one per coordinate), the tracks, and how many
    times each member's estimate was restarted."""

    grids: tuple[FloatArray, ...]
    tracks: StallTracks
    restarts: NDArray[np.int64]
    #: Some member has a track.
    active: bool = False
