"""A model of rest: when the user commands nothing, the hand stays where it was left.

The paper's filter has the same position process noise ``Q_p`` whatever the user does, so at rest
its estimate is a random walk driven by the feedback noise: the hand walks away from where the
user left it, without bound. But a hand at rest is held by its servo at the position the
controller commands; without an outside force the feedback says nothing about where it is that
the controller does not already know. This feature says so:

- once the command has been zero for more than ``settle`` samples (the command windows hold no
  planned motion and the servo has brought the hand to the commanded position), the filter's
  update no longer moves the position estimate: after each step the position is set back to where
  it was when the step began, and the velocity slots to zero (the commands that measure them are
  zero);
- the only thing that moves a resting estimate is a restart before the prediction (the push test
  of :mod:`sshc.features.push`, which restarts the estimate where the feedback says the
  environment has put the hand): compliance comes from the evidence of a persistent displacement,
  not from a gain that also follows noise.

The covariance is left as the filter makes it, so when the user commands again the filter is in
its usual steady state. With a command, or during the first ``settle`` samples of zero command,
nothing changes: the step is the filter's (and the other features') bit for bit. Pure functions,
batch-first (``B`` members).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from sshc._validate import BoolArray, FloatArray
from sshc.estimation.plan import FilterPlan
from sshc.features.base import Step

__all__ = ["RestHold", "RestState", "held_state", "resting"]

IntArray = NDArray[np.int64]


@dataclass(frozen=True)
class RestHold:
    """Settings of the rest model.

    Parameters
    ----------
    settle : int
        Samples of zero command before the estimate is held (at least the command window's
        ``d_f + d_c + 1`` samples and the servo's settling time).
    """

    settle: int = 10
    name = "rest_hold"

    def __post_init__(self) -> None:
        value = self.settle
        if isinstance(value, bool) or not isinstance(value, int) or value < 1:
            raise ValueError(f"settle: must be an integer >= 1, got {value!r}")

    def start(self, plan: FilterPlan, positions: FloatArray) -> RestState:
        """No rest yet (a controller starts as if the user had just stopped commanding)."""
        if self.settle < plan.n_slots:
            raise ValueError(
                f"rest_hold.settle: must be at least the command window's {plan.n_slots} samples, "
                f"got {self.settle}"
            )
        size = positions.shape[0]
        zeros = np.zeros(size, dtype=np.int64)
        return RestState(rest=zeros, held=zeros.copy())

    def after(self, state: RestState, step: Step) -> RestState:
        """Set the estimate of each resting member back to where it was when the step began."""
        rest, holding = resting(state.rest, step.command, self.settle)
        state = state._replace(rest=rest)
        if not holding.any():
            return state
        assert step.start_positions is not None
        x = held_state(step.plan, step.state.x, step.start_positions, holding)
        step.state = step.state._replace(x=x)
        step.diagnostics["rest_hold"] = holding
        return state._replace(held=state.held + holding)

    @staticmethod
    def summary(state: RestState) -> dict[str, float]:
        """``rest_held_steps``: member-steps whose estimate the rest model held, summed."""
        return {"rest_held_steps": float(state.held.sum())}


class RestState(NamedTuple):
    """``rest`` (B,): samples since the command was last nonzero; ``held`` (B,): steps held."""

    rest: IntArray
    held: IntArray


def resting(rest: IntArray, command: FloatArray, settle: int) -> tuple[IntArray, BoolArray]:
    """The new rest counts (B,) after ``command`` (B, M) (NaN counts as zero, as the push test
    takes it), and which members rest for more than ``settle`` samples (B,)."""
    moving = np.any(np.where(np.isfinite(command), command, 0.0) != 0.0, axis=1)
    rest = np.where(moving, 0, rest + 1)
    return rest, rest > settle


def held_state(plan: FilterPlan, x: FloatArray, positions: FloatArray, which: BoolArray) -> FloatArray:
    """Means ``x`` (B, n) with the position of the members ``which`` (B,) set to ``positions``
    (B, M) and their velocity slots to zero."""
    m = plan.n_controls
    x = x.copy()
    x[which, :m] = positions[which]
    x[which, m:] = 0.0
    return x
