"""What :class:`~sshc.features.faults.FaultHandling` remembers between steps, what it counts,
the pieces of the step it reads or changes (a member's feedback innovation for the gate, the
covariance kept while a member is blind, the screen of a hold going on), and how it counts."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from sshc._validate import BoolArray, FloatArray
from sshc.estimation.layout import FilterState, expand
from sshc.features.base import Step, replaced

__all__ = ["COUNTERS", "FaultState", "count", "frozen_covariance", "gate_inputs", "held_on"]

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
    last_accepted: FloatArray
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
