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
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from sshc._validate import BoolArray, FloatArray
from sshc.estimation.plan import FeedbackReduction, FilterPlan
from sshc.features.base import Step, replaced
from sshc.features.evidence import FeedbackPositions
from sshc.features.stall_tracks import (
    PENDING,
    StallTracks,
    Unlocated,
    Unreduced,
    advance_tracks,
    condition_tracks,
    gathered,
    initial_tracks,
    moved_on_lanes,
    settled_tracks,
    stall_grids,
    stall_quantile,
    stall_quantiles,
    with_arrays,
    with_lanes,
)

__all__ = [
    "PENDING",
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
    no_stall_prior : float
        Prior probability that nothing stopped the hand before the box's edge, in [0, 1) (0: the
        uniform prior over the grid ahead). Above 0 a reversal in free motion restarts less
        often; at the paper's noise a release is then later (docs/results.md).
    """

    restart_quantile: float = 0.2
    grid_step: float = 0.002
    no_stall_prior: float = 0.0
    name = "stall_restart"

    def __post_init__(self) -> None:
        for name in ("restart_quantile", "grid_step", "no_stall_prior"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
                raise ValueError(f"{name}: expected a real number, got {value!r}")
        if not 0.0 <= self.no_stall_prior < 1.0:
            raise ValueError(f"no_stall_prior: must lie in [0, 1), got {self.no_stall_prior!r}")
        if not 0.0 < self.restart_quantile < 1.0:
            raise ValueError(f"restart_quantile: must lie in (0, 1), got {self.restart_quantile!r}")
        if not (np.isfinite(self.grid_step) and self.grid_step > 0.0):
            raise ValueError(f"grid_step: must be a finite number > 0, got {self.grid_step!r}")

    def start(self, plan: FilterPlan, positions: FloatArray) -> StallState:
        """No track yet; one contact grid per coordinate over the control box."""
        grids = stall_grids(plan.synergy.control_box, self.grid_step)
        # The stall's free course runs d_c samples late: the servo's delay.
        size = positions.shape[0]
        tracks = initial_tracks(grids, size, plan.params[0].d_c)
        restarts = np.zeros(size, dtype=np.int64)
        # Every row of one parameter set's feedback on an affine map: reduced when the run is formed.
        reduction = plan.reduction(0) if plan.affine is not None and plan.size == 1 else None
        if size != 1:
            return StallState(grids, tracks, restarts, False, None, reduction)
        box = plan.control_box
        lanes = _Lanes((0.0,) * plan.n_controls, tuple(box.lower.tolist()), tuple(box.upper.tolist()))
        return StallState(grids, with_lanes(tracks), restarts, False, lanes, reduction)

    def restart(self, state: StallState, step: Step) -> StallState:
        """Condition the tracks on this step's evidence; restart where a command reverses."""
        if not state.active:  # no track: no evidence to gather, nothing can reverse
            return state
        grids, tracks, restarts, active, lanes, reduction, _ = state
        tracks = gathered(grids, tracks, _evidence(step, reduction))
        command = (
            step.command if step.command_finite else np.where(np.isfinite(step.command), step.command, 0.0)
        )
        if lanes is None:
            if not bool(np.any(tracks.direction * command < 0.0)):
                return tuple.__new__(StallState, (grids, tracks, restarts, active, lanes, reduction, None))
            return self._reversed(state._replace(tracks=tracks), step, command)
        # One member: the tests on Python floats.
        c = step.command_row() if command is step.command else command.tolist()[0]
        starting = False
        for d, ci in zip(lanes.direction, c, strict=True):
            if d * ci < 0.0:
                return self._reversed(state._replace(tracks=tracks), step, command)
            if d == 0.0 and ci != 0.0:
                starting = True
        if starting:  # the after hook begins the track where the restarts leave the estimate
            return tuple.__new__(StallState, (grids, tracks, restarts, active, lanes, reduction, None))
        # Nothing ends or begins: the free course moves on by this command now, as the after
        # hook would move it (only the screen changes the command), and the after hook knows.
        direction, start, free, log_likelihood, pending = tracks
        if type(free) is not tuple:
            free = with_lanes(tracks).free
        free = moved_on_lanes(free, lanes.direction, c, lanes.lower, lanes.upper, step.plan.dt)
        tracks = tuple.__new__(StallTracks, (direction, start, free, log_likelihood, pending))
        return tuple.__new__(StallState, (grids, tracks, restarts, active, lanes, reduction, step))

    def _reversed(self, state: StallState, step: Step, command: FloatArray) -> StallState:
        """The restart where the command turned some tracked coordinate the other way."""
        m = step.plan.n_controls
        x = step.state.x
        tracks, moved, which = restart_on_reversal(self, state.grids, state.tracks, x[:, :m], command)
        state = _with_direction(state, tracks)
        if which.any():
            x, commands = restarted_state(step.plan, x, step.state.commands, moved, which)
            step.state = step.state._replace(x=x, commands=commands)
            step.diagnostics["stall_restarts"] = which.any(axis=1)
            return state._replace(restarts=state.restarts + which.any(axis=1))
        return state

    @staticmethod
    def settled(state: StallState) -> StallState:
        """The state with every gathered evidence sample added to the posteriors (and the free
        course as an array)."""
        return state._replace(tracks=with_arrays(settled_tracks(state.grids, state.tracks)))

    @staticmethod
    def deferred(state: StallState) -> int:
        """Evidence samples gathered and not yet added to the posteriors (:meth:`settled` adds
        them; when they are added changes no number, only when the work is done)."""
        return len(state.tracks.pending)

    @staticmethod
    def summary(state: StallState) -> dict[str, float]:
        """``stall_restarts``: how many reversals restarted an estimate, summed over members."""
        return {"stall_restarts": float(state.restarts.sum())}

    def after(self, state: StallState, step: Step) -> StallState:
        """Begin tracks where the command starts a coordinate moving; move the free courses on."""
        if state.active and state.moved_for is step:  # moved on by the restart hook: nothing begins
            return state
        command = (
            step.command if step.command_finite else np.where(np.isfinite(step.command), step.command, 0.0)
        )
        lanes = state.lanes
        if lanes is not None:  # one member: the tests and the free course on Python floats
            c = step.command_row() if command is step.command else command.tolist()[0]
            if not state.active:  # every direction is 0: a track begins where a command is not
                for ci in c:
                    if ci != 0.0:
                        break
                else:
                    return state  # no track and none beginning (as below)
            elif not any(di == 0.0 and ci != 0.0 for di, ci in zip(lanes.direction, c, strict=True)):
                grids, tracks, restarts, active, _, reduction, _ = state
                direction, start, free, log_likelihood, pending = with_lanes(tracks)
                free = moved_on_lanes(free, lanes.direction, c, lanes.lower, lanes.upper, step.plan.dt)
                tracks = tuple.__new__(StallTracks, (direction, start, free, log_likelihood, pending))
                return tuple.__new__(StallState, (grids, tracks, restarts, active, lanes, reduction, None))
        elif not state.active and not bool(np.any(command != 0.0)):
            # No track and none beginning: the free courses matter only to tracks, and a track
            # that begins sets its own, so advancing them would change nothing that is read.
            return state
        assert step.start_positions is not None
        box = step.plan.control_box
        tracks = advance_tracks(state.grids, state.tracks, step.start_positions, command, box, step.plan.dt)
        if tracks.direction is state.tracks.direction:  # no track began
            return replaced(state, tracks=tracks)
        return _with_direction(state, tracks)


class _Lanes(NamedTuple):
    """One member's directions (``tracks.direction[0]``) and the control box's bounds as floats."""

    direction: tuple[float, ...]
    lower: tuple[float, ...]
    upper: tuple[float, ...]


def _with_direction(state: StallState, tracks: StallTracks) -> StallState:
    """The state with ``tracks`` whose directions may have changed."""
    lanes = state.lanes
    if lanes is not None:
        lanes = lanes._replace(direction=tuple(tracks.direction[0].tolist()))
    return state._replace(tracks=tracks, active=bool(tracks.direction.any()), lanes=lanes)


def _evidence(step: Step, reduction: FeedbackReduction | None) -> FeedbackPositions | Unlocated | Unreduced:
    """This step's evidence sample, to be located when the posteriors are formed where that
    costs less than now: for a map that is not affine (linearising is what costs), and with every
    row of the plan's one affine ``reduction`` in use (located in one call for the run)."""
    if step.has_evidence:
        return step.evidence()
    feedback = step.feedback
    # None (every row) is what evidence_rows finds when the screen passed every row.
    rows = None if step.feedback_valid is None and step.feedback_finite else step.evidence_rows()
    if rows is None and reduction is not None and feedback.flags.c_contiguous:
        # A contiguous row is reduced by the same product alone or stacked with others.
        return tuple.__new__(Unreduced, (reduction, feedback.tolist()))
    plan = step.plan
    if plan.affine is None:
        x = step.state.x
        p = np.ascontiguousarray(x[:, : plan.n_controls])
        return Unlocated(plan, p, step.state.group_param[step.state.group], feedback.copy(), rows)
    return step.evidence()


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
    q = settings.restart_quantile
    for i, grid in enumerate(grids):
        rows = reversing[:, i]
        if not rows.any():
            continue
        direction = tracks.direction[:, i]
        # The estimate has run past the stall if it is past the median (and past the restart point).
        s, median = stall_quantiles(
            grid, tracks.log_likelihood[i], direction, (q, 0.5), settings.no_stall_prior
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


class StallState(NamedTuple):
    """The feature's state: the contact grids (one per coordinate), the tracks, and how many
    times each member's estimate was restarted."""

    grids: tuple[FloatArray, ...]
    tracks: StallTracks
    restarts: NDArray[np.int64]
    #: Some member has a track.
    active: bool = False
    #: One member's directions and box as Python floats (None for a batch).
    lanes: _Lanes | None = None
    #: The plan's reduction of every feedback row, if it has one parameter set and an affine map.
    reduction: FeedbackReduction | None = None
    #: The step whose command the restart hook has already moved the free course on by.
    moved_for: object = None
