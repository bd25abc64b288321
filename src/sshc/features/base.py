"""What a feature of the SSHC is: a part that acts at fixed points of the one filter's step.

A feature is an immutable settings object with :meth:`Feature.start` (its state for B members)
and any of these hooks, which the controller (:class:`~sshc.controllers.sshc.BatchedSSHC`) calls
in its feature order at each step:

``screen(state, step)``
    read the raw inputs and decide what the filter may use (missing and implausible feedback, bad
    commands, the watchdog);
``restart(state, step)``
    move the estimate before the prediction (the stall and push restarts);
``noise(state, step)``
    a factor ``(B,)`` on ``Q_p`` for this prediction (adaptive noise, holds);
``gate(state, step)``
    look at the tentative update and ask for other feedback rows (innovation gating);
``after(state, step)``
    update the feature's state once the step is done (monitors, tracks, holds);
``guard(state, step)``
    check the joint command before it leaves (output guards).

Each hook returns the feature's new state (and ``noise`` its factor, ``gate`` new rows or None).
Hooks are optional: the controller asks a feature which it has. Features talk through the
:class:`Step` they are handed, never through each other.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, Protocol, TypeVar

import numpy as np

from sshc._validate import BoolArray, FloatArray
from sshc.estimation.filter import Predicted
from sshc.estimation.kernels.base import Posterior
from sshc.estimation.layout import FilterState
from sshc.estimation.plan import FilterPlan
from sshc.features.evidence import (
    FeedbackPositions,
    feedback_evidence,
    reduced_information,
    reduced_position_row,
)
from sshc.synergy.base import Box

__all__ = ["HOOKS", "Feature", "Step", "clip", "constant_mask", "replaced", "replacer"]

#: The hooks, in the order the controller calls them within a step.
HOOKS = ("screen", "restart", "noise", "gate", "after", "guard")


class Feature(Protocol):
    """A part of the SSHC controller (see the module docstring)."""

    name: str

    def start(self, plan: FilterPlan, positions: FloatArray) -> Any:
        """The feature's state for B members at rest at ``positions`` (B, M)."""
        ...


class Step:
    """One step of B members as the features see it (the controller fills it as the step goes).

    Attributes
    ----------
    plan : FilterPlan
    feedback : ndarray, shape (B, N)
        The joint feedback as read (NaN: missing).
    command : ndarray, shape (B, M)
        The command as read; ``screen`` may replace entries (NaN: missing, 0: timed out).
    feedback_valid : ndarray of bool, shape (B, N), or None
        Feedback rows the filter and the restarts may use (None: all).
    hold : ndarray of bool, shape (B,)
        Members whose output is held this step (no command anywhere; feedback not used).
    no_hold : ndarray of bool, shape (B,)
        The read-only all-False mask ``hold`` starts as (:func:`constant_mask`), for identity tests.
    initial_state : FilterState
        The filter's state when the step began.
    state : FilterState
        The filter's state; ``restart`` may move its means and windows.
    predicted, posterior
        The prediction and the (tentative) update, once they exist.
    feedback_finite, command_finite : bool
        True once every feedback (command) entry is known to be finite (saves checking again).
    outliers : ndarray of bool, shape (B, N), or None
        Rows left out of this sample only (a jump, a gated reading), a subset of the rows left
        out: the mean is updated without them, the covariance as if they had been read (None:
        none).
    restarted : ndarray of bool, shape (B,), or None
        Members whose estimate the ``restart`` hooks moved this step (None: none moved), set by
        the controller once they have run.
    feedback_used : ndarray of bool, shape (B, N), or None
        The rows the update finally used (after gating), once it is done.
    nis_computed : bool
        True when ``posterior.feedback_nis`` holds the feedback block's NIS on those rows (the
        controller asks the kernel for it when a feature gates; otherwise it may be zeros).
    joint_command : ndarray, shape (B, N), or None
        The output, once formed.
    diagnostics : dict
        Per-step records features add (``str -> ndarray of shape (B,)``).
    """

    __slots__ = (
        "_command_row",
        "_evidence",
        "_feedback_row",
        "_start_state",
        "command",
        "command_finite",
        "diagnostics",
        "feedback",
        "feedback_finite",
        "feedback_used",
        "feedback_valid",
        "hold",
        "initial_state",
        "joint_command",
        "nis_computed",
        "no_hold",
        "outliers",
        "plan",
        "position",
        "posterior",
        "predicted",
        "q_scale",
        "r_scale",
        "restarted",
        "state",
    )

    def __init__(
        self, plan: FilterPlan, state: FilterState, feedback: FloatArray, command: FloatArray
    ) -> None:
        self.plan = plan
        self.initial_state = state
        self.state = state
        self.feedback = feedback
        self.command = command
        self.feedback_valid: BoolArray | None = None
        self.feedback_finite = False
        self.command_finite = False
        self.hold: BoolArray = constant_mask((state.size,), False)
        self.no_hold = self.hold
        self.q_scale: FloatArray | None = None
        self.r_scale: FloatArray | None = None
        self.feedback_used: BoolArray | None = None
        self.restarted: BoolArray | None = None
        self.outliers: BoolArray | None = None
        self.nis_computed = False
        self.predicted: Predicted | None = None
        self.posterior: Posterior | None = None
        self.joint_command: FloatArray | None = None
        self.position: FloatArray | None = None
        self._start_state: FilterState | None = None
        self.diagnostics: dict[str, Any] = {}
        self._evidence: FeedbackPositions | None = None
        self._feedback_row: list[float] | None = None
        self._command_row: tuple[FloatArray, list[float]] | None = None

    @property
    def size(self) -> int:
        return self.state.size

    def started(self) -> None:
        """Record :attr:`state` as the one the prediction starts from (the controller calls this
        once the ``restart`` hooks have run)."""
        self._start_state = self.state

    @property
    def start_positions(self) -> FloatArray | None:
        """``(B, M)``: the estimates the prediction started from (after the ``restart`` hooks), or
        None before it."""
        start = self._start_state
        return None if start is None else start.x[:, : self.plan.n_controls]

    def usable_feedback(self) -> BoolArray:
        """``(B, N)``: the rows the filter may use (finite, and valid by ``screen``)."""
        if self.feedback_finite:
            if self.feedback_valid is not None:
                return self.feedback_valid.copy()
            return constant_mask(self.feedback.shape, True)
        finite = np.isfinite(self.feedback)
        return finite if self.feedback_valid is None else finite & self.feedback_valid

    def feedback_row(self) -> list[float]:
        """The first member's feedback as read, as Python floats (made once; not to be changed)."""
        row = self._feedback_row
        if row is None:
            row = self._feedback_row = self.feedback.tolist()[0]
        return row

    def command_row(self) -> list[float]:
        """The first member's :attr:`command` as Python floats, made once for each array a hook
        puts there (not to be changed)."""
        cached = self._command_row
        if cached is None or cached[0] is not self.command:
            cached = self._command_row = (self.command, self.command.tolist()[0])
        return cached[1]

    def evidence(self) -> FeedbackPositions:
        """Where the usable feedback puts each member's hand on the manifold (computed once)."""
        if self._evidence is None:
            self._evidence = feedback_evidence(self.plan, self.state, self.feedback, self.evidence_rows())
        return self._evidence

    def evidence_row(self) -> tuple[list[float], FloatArray]:
        """One member's :meth:`evidence`: its position as M Python floats and its information
        ``(1, M, M)``, the same numbers (an affine map's reduction of a plain reading is formed on
        Python floats, without the arrays; otherwise :meth:`evidence`'s)."""
        plan = self.plan
        if (
            self._evidence is None
            and self.feedback_finite
            and self.feedback_valid is None
            and plan.affine is not None
            and plan.size == 1
            and self.state.size == 1
        ):
            red = plan.reduction(0)
            if red is not None:
                return reduced_position_row(red, self.feedback_row()), reduced_information(red)
        located = self.evidence()
        return located.positions.tolist()[0], located.information

    def evidence_rows(self) -> BoolArray | None:
        """The feedback rows :meth:`evidence` locates the hand from (None: all)."""
        plain = self.feedback_valid is None and (self.feedback_finite or np.isfinite(self.feedback).all())
        return None if plain else self.usable_feedback()

    @property
    def has_evidence(self) -> bool:
        """Whether :meth:`evidence` has been computed this step."""
        return self._evidence is not None


_MASKS: dict[tuple[tuple[int, ...], bool], BoolArray] = {}


def constant_mask(shape: tuple[int, ...], value: bool) -> BoolArray:
    """A read-only boolean array of ``shape`` filled with ``value`` (made once per shape): the
    masks of a plain step, which the features read and never write."""
    key = (shape, value)
    out = _MASKS.get(key)
    if out is None:
        if len(_MASKS) > 64:
            _MASKS.clear()
        out = np.full(shape, value, dtype=bool)
        out.flags.writeable = False
        _MASKS[key] = out
    return out


def clip(box: Box, x: FloatArray) -> FloatArray:
    """``x`` ``(..., M)`` clipped into ``box``: :meth:`Box.clip`'s values (``numpy.clip``'s, NaN
    kept, a bound where ``x`` equals it) in two ufunc calls instead of its wrapper's several."""
    return np.minimum(box.upper, np.maximum(box.lower, x))


Record = TypeVar("Record", bound=tuple[Any, ...])
_FIELDS: dict[type, dict[str, int]] = {}


def replaced(record: Record, **changes: Any) -> Record:
    """``record._replace(**changes)`` for a NamedTuple ``record``, in fewer calls: the hooks make
    several such copies of their states at every step."""
    cls = type(record)
    index = _FIELDS.get(cls)
    if index is None:
        index = _FIELDS[cls] = {name: i for i, name in enumerate(cls._fields)}  # type: ignore[attr-defined]
    values = list(record)
    for name, value in changes.items():
        values[index[name]] = value
    return tuple.__new__(cls, values)


def replacer(cls: type[Record], *names: str) -> Callable[..., Record]:
    """A function ``(record, *values) -> record``: :func:`replaced` of the fields ``names`` of the
    NamedTuple class ``cls`` by ``values``, in that order, with the fields' places found once (a
    hook that copies its state at every step makes one)."""
    fields: tuple[str, ...] = cls._fields  # type: ignore[attr-defined]
    unknown = [name for name in names if name not in fields]
    if unknown or not names or len(set(names)) != len(names):
        raise ValueError(f"names: expected distinct fields of {cls.__name__}, got {list(names)}")
    index = [fields.index(name) for name in names]
    new = tuple.__new__
    if len(index) == 1:
        (i,) = index

        def replace_one(record: Record, value: Any) -> Record:
            out = list(record)
            out[i] = value
            return new(cls, out)

        return replace_one
    if len(index) == 2:
        i, j = index

        def replace_two(record: Record, first: Any, second: Any) -> Record:
            out = list(record)
            out[i] = first
            out[j] = second
            return new(cls, out)

        return replace_two

    def replace_many(record: Record, *values: Any) -> Record:
        out = list(record)
        for i, value in zip(index, values, strict=True):
            out[i] = value
        return new(cls, out)

    return replace_many
