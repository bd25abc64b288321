"""What :class:`~sshc.features.faults.FaultHandling` remembers between steps, what it counts,
the pieces of the step it reads or changes (a member's feedback innovation for the gate, the
covariance kept while a member is blind, the screen of a hold going on), and how it counts."""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from sshc._validate import BoolArray, FloatArray
from sshc.estimation.layout import FilterState, expand
from sshc.features.base import Step, replaced, replacer

__all__ = [
    "COUNTERS",
    "FaultState",
    "count",
    "counts_summary",
    "frozen_covariance",
    "gate_inputs",
    "held_on",
    "left_out",
    "plain_batch",
    "plain_row",
    "plain_screen",
    "steps_covering",
]

IntArray = NDArray[np.int64]

#: What :class:`~sshc.features.faults.FaultHandling` counts, per member.
COUNTERS = (
    "steps",
    "feedback_missing",
    "feedback_rejected",
    "stuck_samples",
    "jumps_rejected",
    "joints_gated",
    "joints_readmitted",
    "blocks_gated",
    "commands_missing",
    "commands_rejected",
    "watchdog_steps",
    "watchdog_trips",
    "hold_steps",
    "output_faults",
    "estimator_faults",
    "model_faults",
    "updates_skipped",
)


class FaultState(NamedTuple):
    """Per-member memory of :class:`~sshc.features.faults.FaultHandling` (B members, N joints,
    M components)."""

    since_valid: IntArray
    timed_out: BoolArray
    last_reading: FloatArray
    repeats: IntArray
    alive: BoolArray
    joint_run: IntArray
    block_run: IntArray
    holding: BoolArray
    #: The output positions (B, M) of the last ``d_c + 1`` steps, oldest first.
    recent: tuple[FloatArray, ...]
    last_output: FloatArray
    counts: dict[str, IntArray]
    lower: FloatArray
    upper: FloatArray
    watchdog_steps: int
    #: The feedback accepted at the last step (NaN where none was), (B, N); None: one member's
    #: is ``last_row``.
    last_accepted: FloatArray | None
    jump_limit: FloatArray
    #: No command component counting towards or past the watchdog (``since_valid`` and
    #: ``timed_out`` all zero).
    quiet: bool = True
    #: Every sensor alive.
    all_alive: bool = True
    #: No joint or block with a gating failure count.
    runs_clear: bool = True
    #: Some member holding.
    any_holding: bool = False
    #: Steps screened (every member steps together): the ``steps`` count.
    steps: int = 0
    #: ``lower``, ``upper`` and the rows of ``jump_limit`` as Python floats (one member's screen).
    bounds: tuple[list[float], list[float], tuple[list[float], ...]] = ([], [], ())
    #: The gate's grace after a restart, in steps (``Gating.after_restart_s``; 0: none).
    grace_steps: int = 0
    #: The ``steps`` count at each member's last restart, (B,).
    last_restart: IntArray | None = None
    #: No member's gate is open from this ``steps`` count on.
    grace_until: int = 0
    #: One member's last accepted feedback as Python floats, where ``last_accepted`` is None.
    last_row: list[float] | None = None
    #: The ``steps`` count at each member's last reading left out by the jump test or the gate, (B,).
    last_left_out: IntArray | None = None
    #: Steps without one after which a single reading left out is an outlier (``Gating.outlier_after_s``).
    outlier_steps: int = 0


def steps_covering(seconds: float, dt: float) -> int:
    """Whole steps of ``dt`` covering ``seconds``."""
    return math.ceil(seconds / dt - 1e-9)


#: Each counter but ``steps`` and the key of its rate in :func:`counts_summary`.
_RATE_KEYS = tuple((k, f"{k}_rate") for k in COUNTERS if k != "steps")


def counts_summary(state: FaultState) -> dict[str, float]:
    """Counts since the start, summed over members, each also as ``*_rate`` per member-step."""
    # Integer counts: a Python sum of a few members' counts is exact and cheaper than numpy's.
    steps = float(state.steps * state.since_valid.shape[0])
    out = {"steps": steps}
    out |= {k: float(sum(v.tolist()) if v.shape[0] <= 64 else v.sum()) for k, v in state.counts.items()}
    for key, rate in _RATE_KEYS:
        out[rate] = out[key] / steps if steps else 0.0
    return out


def left_out(state: FaultState, left: BoolArray) -> tuple[FaultState, BoolArray | None]:
    """The state with ``left`` (B, N), this step's readings left out, recorded; and those of
    ``left`` that are outliers (each the only one its member left out, after
    ``outlier_steps`` steps without any), or None."""
    assert state.last_left_out is not None
    members = left.any(axis=1)
    single = (state.steps - state.last_left_out > state.outlier_steps) & (left.sum(axis=1) == 1)
    last = np.where(members, state.steps, state.last_left_out)
    outliers = left & single[:, None]
    return state._replace(last_left_out=last), outliers if outliers.any() else None


_S_F: dict[int, tuple[FloatArray, tuple[int, int], FloatArray]] = {}


def gate_inputs(step: Step, b: int, used: BoolArray | None = None) -> tuple[FloatArray, FloatArray]:
    """Member ``b``'s feedback innovation (0 off ``used``; None: every row) and its covariance
    ``S_f = J P_pp J^T + R_f`` at the prediction."""
    plan, predicted = step.plan, step.predicted
    assert predicted is not None
    m = plan.n_controls
    if predicted.linearisation is None:
        assert plan.affine is not None
        value = plan.affine[0] + plan.affine[1] @ predicted.prior.x[b, :m]
        jac = plan.affine[1]
    else:
        value, jac = predicted.linearisation.value[b], predicted.linearisation.jacobian[b]
    g = int(predicted.state.group[b])
    k = int(predicted.state.group_param[g])
    prior_p = predicted.prior.P
    cached = _S_F.get(id(prior_p)) if predicted.linearisation is None else None
    if cached is not None and cached[0] is prior_p and cached[1] == (g, k):
        s_f = cached[2]
    else:
        s_f = jac @ prior_p[g][:m, :m] @ jac.T + plan.r_f[k]
        if predicted.linearisation is None and not prior_p.flags.writeable:
            # A settled covariance is the factor memo's own read-only array, the same object
            # step after step: its S_f (of an affine map) is formed once.
            if len(_S_F) > 16:
                _S_F.clear()
            s_f.flags.writeable = False
            _S_F[id(prior_p)] = (prior_p, (g, k), s_f)
    innovation = step.feedback[b] - value
    if used is not None:
        innovation = np.where(used, innovation, 0.0)
    return innovation, s_f


def frozen_covariance(new: FilterState, old: FilterState, blind: BoolArray) -> FilterState:
    """``new`` with the covariance of each blind member as it was before the step: while no
    feedback is used the hand is held by its servo, so its uncertainty does not grow, and the
    first samples after an outage weigh no more than any other (the mean still moves)."""
    if new.P.shape[0] == 1 and old.P.shape[0] == 1 and blind.all():
        return FilterState(new.x, old.P, new.commands, new.group, new.group_param)
    new_e, old_e = expand(new), expand(old)
    p = np.where(blind[:, None, None], old_e.P, new_e.P)
    return new_e._replace(P=p)


def count(counts: dict[str, np.ndarray], key: str, mask: BoolArray, *, once: bool = False) -> None:
    """Add to each member's ``counts[key]`` its True entries of ``mask`` (B, ...), or with ``once``
    1 if it has any. One member: a single count without an axis (the same integers)."""
    if mask.shape[0] == 1:
        hits = np.count_nonzero(mask)
        if hits:
            counts[key] += 1 if once else hits
    elif once:
        counts[key] += mask.reshape(mask.shape[0], -1).any(axis=1)
    else:
        counts[key] += np.count_nonzero(mask.reshape(mask.shape[0], -1), axis=1)


def held_on(max_command: float, state: FaultState, step: Step, valid: BoolArray) -> FaultState | None:
    """The fault handling's command screen of one member whose every component had timed out
    and has no valid value again (a hold going on), or None if a component is valid: what the
    general path finds, without its masks. Every component counts one more sample without a
    value and stays timed out (nothing enters the time-out, nothing to cancel); the command is
    zero; the member holds (``valid``, its feedback rows, all left out)."""
    command = step.command[0].tolist()
    top = max_command
    if any(abs(v) <= top for v in command):  # NaN and inf fail this
        return None
    counts = state.counts
    missing = sum(1 for v in command if v != v)
    if missing:
        counts["commands_missing"] += missing
    if missing < len(command):
        counts["commands_rejected"] += len(command) - missing
    counts["watchdog_steps"] += 1
    counts["hold_steps"] += 1
    step.command = np.zeros((1, len(command)))
    valid[:] = False
    step.feedback_valid = valid
    step.hold = np.ones(1, dtype=bool)
    return replaced(state, since_valid=state.since_valid + 1, quiet=False)


def plain_row(state: FaultState, step: Step, max_command: float) -> list[float] | None:
    """One member's feedback as Python floats when every reading lies within the plausible range
    and no further from the last accepted one than its jump limit (infinite without gating), and
    every command component is finite and at most ``max_command``: the screen then leaves
    everything in. Otherwise None."""
    lower, upper, limits = state.bounds
    s = step.state
    limit = limits[0] if len(limits) == 1 else limits[int(s.group_param[s.group[0]])]
    accepted = state.last_accepted
    last: list[float] = accepted.tolist()[0] if accepted is not None else state.last_row or []
    row = step.feedback_row()
    for x, lo, hi, y, d in zip(row, lower, upper, last, limit, strict=True):
        if not lo <= x <= hi or abs(x - y) > d:
            return None
    for v in step.command_row():
        if not abs(v) <= max_command:  # NaN fails this
            return None
    return row


def plain_batch(state: FaultState, step: Step, max_command: float, gating: bool) -> bool:
    """:func:`plain_row`'s test for a batch: True when the screen leaves everything in."""
    q_f, v_c = step.feedback, step.command
    if not (bool(np.all(q_f >= state.lower)) and bool(np.all(q_f <= state.upper))):
        return False
    if gating:
        assert state.last_accepted is not None  # a batch keeps its arrays
        jump_limit = state.jump_limit[step.state.group_param[step.state.group]]
        if bool(np.any(np.abs(q_f - state.last_accepted) > jump_limit)):
            return False
    return bool(np.all(np.abs(v_c) <= max_command))


# The screen's copies of the state at a plain step.
_STEPPED = replacer(FaultState, "steps")
_ACCEPTED = replacer(FaultState, "last_accepted", "steps")
_ACCEPTED_ROW = replacer(FaultState, "last_accepted", "last_row", "steps")
_ROW = replacer(FaultState, "last_row", "steps")


def plain_screen(state: FaultState, step: Step, max_command: float, gating: bool) -> FaultState | None:
    """The screen's new state when every reading is plausible, no reading jumps, every command
    is valid and no component has timed out (what its general path finds in this case, in one
    pass; the step's inputs are then marked finite), or None when the step is not plain."""
    if step.feedback.shape[0] == 1:
        row = plain_row(state, step, max_command)
        if row is None:
            return None
        step.feedback_finite = step.command_finite = True
        if not gating:
            return _STEPPED(state, state.steps + 1)
        if state.last_accepted is None:
            return _ROW(state, row, state.steps + 1)
        return _ACCEPTED_ROW(state, None, row, state.steps + 1)
    if not plain_batch(state, step, max_command, gating):
        return None
    step.feedback_finite = step.command_finite = True
    if gating:
        return _ACCEPTED(state, step.feedback.copy(), state.steps + 1)
    return _STEPPED(state, state.steps + 1)
