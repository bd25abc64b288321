"""Fault handling: bad sensors, bad commands, a silent decoder and bad numbers, for B members.

:class:`FaultHandling` is one feature of the SSHC controller (:mod:`sshc.features.base`):

* **screen**: non-finite feedback, feedback further than ``feedback_margin`` outside the joint
  limits, joints declared dead and (optionally) stuck sensors are left out of the update and out
  of the restarts' evidence; command components that are NaN are missing, +-inf or beyond
  ``max_command`` are rejected, and neither is ever integrated;
* **watchdog**: after ``watchdog_s`` without a valid value a command component is taken as zero
  and the motion still planned ahead of the hand (its missing entries in the ``d_c + 1`` newest
  slots) is cancelled. When every component has timed out the member holds: its estimate is moved
  so that the output is the position commanded ``d_c + 1`` samples ago (where the servo has
  brought the hand) with no planned motion, and feedback no longer moves it;
* **noise**: while a member uses no feedback (a hold, a blackout, every sensor dead) its position
  process noise is off and its covariance is kept as it was, so the first feedback after an
  outage of any length moves the hand no more than any other sample would;
* **jumps**: with gating on, a reading further from the joint's last accepted reading than
  ``joint_threshold`` standard deviations of a difference of two noise samples is left out of
  this step (the filter's update and the restarts' evidence alike), and the next reading is taken
  whatever it is: a one-sample spike is dropped before anything weighs it, a real change (a push,
  a contact) is taken from its second sample on. A reading left out alone is an outlier (see
  :mod:`sshc.features.gating`): the covariance is updated as if it had been read;
* **gate**: innovation gating of the feedback (:mod:`sshc.features.gating`), run only on members
  whose feedback NIS could exceed a threshold;
* **guard**: the joint command is always finite and inside the joint limits; if ``G`` raises or
  returns non-finite values the last safe output is held.

Counts of everything it did are kept per member (:meth:`FaultHandling.summary` of its state).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from sshc._validate import BoolArray, FloatArray, as_positive
from sshc.estimation.plan import FilterPlan
from sshc.features.base import Step, replaced, replacer
from sshc.features.fault_state import (
    COUNTERS,
    FaultState,
    count,
    counts_summary,
    frozen_covariance,
    gate_inputs,
    held_on,
    left_out,
    plain_screen,
    steps_covering,
)
from sshc.features.gating import (
    Gating,
    gate_feedback,
    passed_runs,
    passes_first_test,
    passes_precision_test,
)

# The guard's copy of the state at every step.
_OUTPUT = replacer(FaultState, "recent", "last_output")


# FaultState and COUNTERS live in fault_state and are re-exported: they are what this feature keeps.
__all__ = ["COUNTERS", "FaultHandling", "FaultState"]


@dataclass(frozen=True)
class FaultHandling:
    """Settings of the fault handling (see the module docstring).

    Parameters
    ----------
    gating : Gating or None
        Innovation gate settings; None: no gating.
    watchdog_s : float
        Seconds without a valid value after which a command component is taken as zero.
    max_command : float
        Largest plausible command velocity magnitude, control-space units per second.
    feedback_margin : float
        Readings further than this outside the joint limits are discarded as impossible.
    stuck_samples : int or None
        A joint whose reading repeats bit for bit this many samples in a row is left out until it
        changes (None: off; analogue noise never repeats, a quantised encoder at rest may).
    """

    gating: Gating | None = field(default_factory=Gating)
    watchdog_s: float = 0.1
    max_command: float = 10.0
    feedback_margin: float = 10.0
    stuck_samples: int | None = None
    name = "fault_handling"

    def __post_init__(self) -> None:
        if self.gating is not None and not isinstance(self.gating, Gating):
            raise ValueError(f"gating: expected Gating or None, got {type(self.gating).__name__}")
        object.__setattr__(self, "watchdog_s", as_positive("watchdog_s", self.watchdog_s))
        object.__setattr__(self, "max_command", as_positive("max_command", self.max_command))
        object.__setattr__(self, "feedback_margin", as_positive("feedback_margin", self.feedback_margin))
        stuck = self.stuck_samples
        if stuck is not None and (isinstance(stuck, bool) or not isinstance(stuck, int) or stuck < 2):
            raise ValueError(f"stuck_samples: must be an integer >= 2 or None, got {stuck!r}")

    # -- state ------------------------------------------------------------------------------
    def start(self, plan: FilterPlan, positions: FloatArray) -> FaultState:
        """Nothing seen yet; the hand at rest at ``positions`` (B, M)."""
        size = positions.shape[0]
        m, n = plan.n_controls, plan.n_joints
        limits = plan.synergy.joint_limits
        jump_limit = (
            np.full((plan.size, n), np.inf)
            if self.gating is None
            else self.gating.joint_threshold * np.sqrt(2.0 * np.stack([np.diag(r) for r in plan.r_f]))
        )
        lower = np.nan_to_num(limits.lower - self.feedback_margin, neginf=-np.inf)
        upper = np.nan_to_num(limits.upper + self.feedback_margin, posinf=np.inf)
        return FaultState(
            since_valid=np.zeros((size, m), dtype=np.int64),
            timed_out=np.zeros((size, m), dtype=bool),
            last_reading=np.full((size, n), np.nan),
            repeats=np.zeros((size, n), dtype=np.int64),
            alive=np.ones((size, n), dtype=bool),
            joint_run=np.zeros((size, n), dtype=np.int64),
            block_run=np.zeros(size, dtype=np.int64),
            holding=np.zeros(size, dtype=bool),
            recent=(positions.copy(),) * (plan.params[0].d_c + 1),
            last_output=np.zeros((size, n)),
            counts={k: np.zeros(size, dtype=np.int64) for k in COUNTERS if k != "steps"},
            last_accepted=np.full((size, n), np.nan),
            jump_limit=jump_limit,
            lower=lower,
            upper=upper,
            bounds=(lower.tolist(), upper.tolist(), tuple(row.tolist() for row in jump_limit)),
            watchdog_steps=max(1, steps_covering(self.watchdog_s, plan.dt)),
            grace_steps=0 if self.gating is None else steps_covering(self.gating.after_restart_s, plan.dt),
            last_restart=np.full(size, -(2**62), dtype=np.int64),  # none yet
            last_left_out=np.full(size, -(2**62), dtype=np.int64),
            outlier_steps=0 if self.gating is None else steps_covering(self.gating.outlier_after_s, plan.dt),
            quiet=True,
            all_alive=True,
            runs_clear=True,
            any_holding=False,
        )

    # -- hooks -------------------------------------------------------------------------------
    def screen(self, state: FaultState, step: Step) -> FaultState:
        """Decide which feedback rows and command components the filter may use."""
        counts = state.counts
        q_f, v_c = step.feedback, step.command
        if state.quiet and state.all_alive and self.stuck_samples is None:
            # Every reading plausible, no jump, every command valid, no component timed out: what
            # the general path below finds in this case, in one pass.
            plain = plain_screen(state, step, self.max_command, self.gating is not None)
            if plain is not None:
                return plain
        state = replaced(state, steps=state.steps + 1)
        finite_f = np.isfinite(q_f)
        valid = finite_f & (q_f >= state.lower) & (q_f <= state.upper)
        if not valid.all():
            count(counts, "feedback_missing", ~finite_f)
            count(counts, "feedback_rejected", finite_f & ~valid)
        if self.gating is not None:
            group = step.state.group_param[step.state.group]
            limit = state.jump_limit[group]
            # Compared only with a reading accepted the step before (NaN otherwise), so the sample
            # after a rejected jump, a gap or a dead spell is always taken.
            last = state.last_accepted if state.last_accepted is not None else np.array([state.last_row])
            jump = valid & (np.abs(q_f - last) > limit)
            if jump.any():
                count(counts, "jumps_rejected", jump)
                valid = valid & ~jump
                state, step.outliers = left_out(state, jump)
            state = state._replace(last_accepted=np.where(valid & state.alive, q_f, np.nan))
        if self.stuck_samples is not None:
            repeats = np.where(finite_f & (q_f == state.last_reading), state.repeats + 1, 0)
            state = state._replace(repeats=repeats, last_reading=np.where(valid, q_f, np.nan))
            stuck = repeats >= self.stuck_samples - 1
            count(counts, "stuck_samples", stuck)
            valid &= ~stuck
            if step.outliers is not None:
                step.outliers = step.outliers & ~stuck
        valid &= state.alive
        if step.outliers is not None:
            step.outliers = step.outliers & state.alive

        if v_c.shape[0] == 1 and state.timed_out.all():
            held = held_on(self.max_command, state, step, valid)
            if held is not None:
                return held
        command_ok = np.isfinite(v_c) & (np.abs(v_c) <= self.max_command)
        if command_ok.all() and not state.timed_out.any():
            hold = np.zeros(step.size, dtype=bool)
            if not state.since_valid.any():
                step.feedback_valid = None if valid.all() else valid
                step.hold = hold
                return state
            since = np.zeros_like(state.since_valid)
            timed_out = state.timed_out
        else:
            missing = np.isnan(v_c)
            count(counts, "commands_missing", missing)
            count(counts, "commands_rejected", ~(missing | command_ok))
            since = np.where(command_ok, 0, state.since_valid + 1)
            timed_out = since >= state.watchdog_steps
            entering = timed_out & ~state.timed_out
            count(counts, "watchdog_trips", entering)
            count(counts, "watchdog_steps", timed_out, once=True)
            used = np.where(command_ok, v_c, np.nan)
            used[timed_out] = 0.0
            step.command = used
            if entering.any():
                # Cancel the motion planned ahead of the hand: the missing entries of the newest slots.
                d_c = step.plan.params[0].d_c
                commands = step.state.commands.copy()
                if d_c:
                    future = commands[:, -d_c:]
                    cancel = np.isnan(future) & entering[:, None, :]
                    future[cancel] = 0.0
                step.state = step.state._replace(commands=commands)
        hold = np.array(timed_out.all(axis=1), dtype=bool)
        count(counts, "hold_steps", hold, once=True)
        valid &= ~hold[:, None]
        if step.outliers is not None:
            step.outliers = step.outliers & ~hold[:, None]
        step.feedback_valid = None if valid.all() else valid
        step.hold = hold
        quiet = not (since.any() or timed_out.any())
        return state._replace(since_valid=since, timed_out=timed_out, quiet=quiet)

    def noise(self, state: FaultState, step: Step) -> FloatArray | None:
        """No position process noise for members that use no feedback this step."""
        if step.feedback_valid is None and (step.hold is step.no_hold or not step.hold.any()):
            return None
        valid = step.feedback_valid
        if valid is not None and not valid.any():  # no member uses a row (a hold, a blackout)
            step.diagnostics["blind"] = np.ones(step.size, dtype=bool)
            return np.zeros(step.size)
        blind = step.hold | ~np.any(step.usable_feedback(), axis=1)
        if not blind.any():
            return None
        step.diagnostics["blind"] = blind
        return np.where(blind, 0.0, 1.0)

    def gate(self, state: FaultState, step: Step) -> tuple[FaultState, BoolArray | None]:
        """Gate the feedback of members whose NIS exceeds a threshold; the rows to use instead."""
        gating = self.gating
        if gating is None:
            return state, None
        assert step.posterior is not None and step.predicted is not None
        open_gate: BoolArray | None = None
        if step.restarted is not None and state.grace_steps:
            assert state.last_restart is not None
            restarted_at = np.where(step.restarted, state.steps, state.last_restart)
            state = replaced(state, last_restart=restarted_at, grace_until=state.steps + state.grace_steps)
        if state.steps < state.grace_until:  # some member's estimate was moved a moment ago
            assert state.last_restart is not None
            if state.last_restart.shape[0] == 1:
                return state, None  # one member: the one moved (grace_until counts from its restart)
            open_gate = state.steps - state.last_restart < state.grace_steps
            if open_gate.all():
                return state, None
        nis = step.posterior.feedback_nis
        largest = float(nis[0]) if nis.shape[0] == 1 else float(nis.max())
        if state.runs_clear and not gating.block and open_gate is None:
            if largest <= gating.joint_threshold**2:
                return state, None  # no joint can fail the test (the module docstring of gating)
            if (
                not gating.huber
                and nis.shape[0] == 1
                and step.feedback_valid is None
                and step.feedback_finite
            ):
                # One member using every row: the first test of the gate; nothing is gated if it passes.
                precision = step.posterior.feedback_precision
                if precision is not None and step.predicted.linearisation is not None:
                    innovation = step.feedback[0] - step.predicted.linearisation.value[0]
                    if passes_precision_test(gating, innovation, precision):
                        return state, None
                else:
                    innovation, s_f = gate_inputs(step, 0)
                    if passes_first_test(gating, innovation, s_f):  # every row used
                        return state, None
        used = step.usable_feedback()
        dof = used.sum(axis=1)
        suspect = (nis > gating.joint_threshold**2) | (state.block_run > 0)
        if gating.block:
            suspect |= nis > np.array([gating.nis_threshold(int(d)) if d else np.inf for d in dof])
        suspect |= np.any(state.joint_run > 0, axis=1)
        if open_gate is not None:
            suspect &= ~open_gate  # a member whose estimate a restart moved is not tested
        run, block_run = state.joint_run, state.block_run
        if not suspect.any():
            return state, None
        run, block_run = run.copy(), block_run.copy()
        accepted = used.copy()
        quiet_gate = not (gating.huber or gating.block)
        for b in np.flatnonzero(suspect):
            innovation, s_f = gate_inputs(step, int(b), used[b])
            if (
                quiet_gate
                and not (run[b].any() or block_run[b])
                and passes_first_test(gating, innovation, s_f, used[b])
            ):
                continue  # what gate_feedback finds when no joint fails: nothing gated, no count
            result = gate_feedback(gating, innovation, s_f, used[b], run[b], int(block_run[b]))
            accepted[b] = result.accepted
            run[b], block_run[b] = result.joint_run, result.block_run
            state.counts["joints_gated"][b] += len(result.gated)
            state.counts["joints_readmitted"][b] += len(result.readmitted)
            state.counts["blocks_gated"][b] += int(result.block_gated)
        clear = ~suspect
        if clear.any():
            run[clear] = passed_runs(run[clear], used[clear], gating.readmit_after)
            block_run[clear] = 0
        runs_clear = not (run.any() or block_run.any())
        state = state._replace(joint_run=run, block_run=block_run, runs_clear=runs_clear)
        if np.array_equal(accepted, used):
            return state, None
        left = used & ~accepted
        jumped = step.outliers
        state, step.outliers = left_out(state, left)
        if jumped is not None:  # a jump and a gated reading at one step: neither is an outlier
            earlier = jumped & ~left.any(axis=1, keepdims=True)
            step.outliers = earlier if step.outliers is None else step.outliers | earlier
        return state, accepted

    def after(self, state: FaultState, step: Step) -> FaultState:
        """Start a hold: move the estimate to where the servo has brought the hand."""
        none = step.no_hold
        if (
            not step.diagnostics
            and not state.any_holding
            and step.hold is none
            and (step.predicted is None or step.predicted.model_fault is none)
        ):
            return state  # a plain step: nothing to count, no hold before or now
        for key, counter in (("estimator_fault", "estimator_faults"), ("update_skipped", "updates_skipped")):
            if key in step.diagnostics:
                state.counts[counter] += step.diagnostics[key]
        if step.predicted is not None and step.predicted.model_fault.any():
            state.counts["model_faults"] += step.predicted.model_fault
        if "blind" in step.diagnostics:
            step.state = frozen_covariance(step.state, step.initial_state, step.diagnostics["blind"])
        if not state.any_holding and not step.hold.any():
            return state  # no hold before or now: nothing to begin
        entering = step.hold & ~state.holding
        state = replaced(state, holding=step.hold.copy(), any_holding=bool(step.hold.any()))
        if not entering.any():
            return state
        plan = step.plan
        m, d_f, n_slots = plan.n_controls, plan.params[0].d_f, plan.n_slots
        x = step.state.x.copy()
        slots = x[:, m:].reshape(x.shape[0], n_slots, m)
        target = state.recent[0]
        held = slots.copy()
        held[:, d_f:] = 0.0
        position = target - plan.dt * held[:, :d_f].sum(axis=1)
        x[entering, m:] = held[entering].reshape(int(entering.sum()), -1)
        x[entering, :m] = position[entering]
        step.state = step.state._replace(x=x)
        return state

    def guard(self, state: FaultState, step: Step) -> FaultState:
        """Keep the output finite and in the limits; hold the last safe one where ``G`` failed."""
        q, position = step.joint_command, step.position
        assert q is not None and position is not None
        if q.shape[0] == 1:  # one member: its entries on Python floats
            finite = all(map(math.isfinite, q.tolist()[0])) and all(map(math.isfinite, position.tolist()[0]))
        else:  # a finite sum means every entry is finite (huge entries may overflow it: checked in full)
            finite = math.isfinite(q.sum()) and math.isfinite(position.sum())
        ok = None if finite else np.asarray(np.isfinite(q).all(axis=1) & np.isfinite(position).all(axis=1))
        if ok is not None and not ok.all():
            state.counts["output_faults"] += ~ok
            q = np.where(ok[:, None], q, state.last_output)
            position = np.where(ok[:, None], position, state.recent[-1])
            step.joint_command, step.position = q, position
        # The positions are the step's own arrays, never written after the step: kept, not copied.
        return _OUTPUT(state, (*state.recent[1:], position), q.copy())

    @staticmethod
    def with_alive(state: FaultState, joints: object, members: object, alive: bool) -> FaultState:
        """The state with the sensors of ``joints`` (of ``members``, None: all) declared alive or dead."""
        n = state.alive.shape[1]
        idx = np.atleast_1d(np.asarray(joints))
        if idx.dtype.kind not in "iu" or np.any(idx < 0) or np.any(idx >= n):
            raise ValueError(f"joints: expected indices in 0..{n - 1}, got {idx.tolist()}")
        mask = state.alive.copy()
        rows = slice(None) if members is None else np.atleast_1d(np.asarray(members))
        mask[rows, idx] = alive
        return state._replace(alive=mask, all_alive=bool(mask.all()))

    # -- read-outs ---------------------------------------------------------------------------
    @staticmethod
    def summary(state: FaultState) -> dict[str, float]:
        """Counts since the start, summed over members, each also as ``*_rate`` per member-step."""
        return counts_summary(state)
