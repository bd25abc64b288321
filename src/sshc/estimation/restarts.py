"""Restarts of the SSHC's estimate from evidence the filter's fixed gains cannot weigh.

Two tests run beside the filter, each in its own module: the stall posteriors
(:mod:`sshc.estimation.stall`: where did a commanded motion stop? restart there when the command
reverses) and the displacement test at rest (:mod:`sshc.estimation.push`: did the environment
move the resting hand? restart where it went). This module composes them around one filter step,
for B members at once, so that the single and the batched controllers share one implementation:
:func:`before_step` conditions the tests on this step's feedback and moves the state where they
say, :func:`after_step` moves the stall tracks on by this step's command.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from sshc._validate import FloatArray
from sshc.estimation.manifold import feedback_positions
from sshc.estimation.model import SSHCParams
from sshc.estimation.push import PushRestart, PushTracks, initial_push_tracks, push_restart
from sshc.estimation.stall import (
    StallRestart,
    StallTracks,
    advance_tracks,
    condition_tracks,
    initial_tracks,
    restart_on_reversal,
    restarted_state,
    stall_grids,
)
from sshc.synergy.base import Box

__all__ = ["RestartModel", "Restarts", "after_step", "before_step"]


class Restarts(NamedTuple):
    """The tests' state for B members (None where a test is off)."""

    stall: StallTracks | None
    push: PushTracks | None


@dataclass(frozen=True)
class RestartModel:
    """Which tests run, for a filter with ``params`` (its box, delays, dimensions)."""

    params: SSHCParams
    stall: StallRestart | None = None
    push: PushRestart | None = None
    grids: tuple[FloatArray, ...] = field(init=False, repr=False)

    def __post_init__(self) -> None:
        box = self.params.synergy.control_box
        object.__setattr__(
            self, "grids", () if self.stall is None else stall_grids(box, self.stall.grid_step)
        )

    @property
    def active(self) -> bool:
        return self.stall is not None or self.push is not None

    def initial(self, size: int) -> Restarts:
        """B members with nothing observed yet."""
        p = self.params
        # The stall's free course runs d_c samples late: the servo's delay.
        stall = None if self.stall is None else initial_tracks(self.grids, size, p.d_c)
        push = None if self.push is None else initial_push_tracks(self.push, size, p.n_controls, p.n_joints)
        return Restarts(stall, push)


def before_step(
    model: RestartModel,
    restarts: Restarts,
    x: FloatArray,
    commands: FloatArray,
    g_p: FloatArray,
    jacobian: FloatArray,
    feedback: FloatArray,
    command: FloatArray,
    r_f: FloatArray,
) -> tuple[Restarts, FloatArray, FloatArray, FloatArray]:
    """Condition the tests on this step's inputs and restart the state where they say.

    Parameters
    ----------
    x : ndarray, shape (B, n)
        The filters' means after the last step.
    commands : ndarray, shape (B, L, M)
        Their command windows.
    g_p, jacobian : ndarray, shapes (B, N), (B, N, M)
        ``G`` and ``dG/dp`` at the position block of ``x``.
    feedback, command : ndarray, shapes (B, N), (B, M)
    r_f : ndarray, shape (B, N, N)

    Returns
    -------
    (Restarts, x, commands, p)
        The tests' new state, the (possibly restarted) means and windows, and the positions (B, M)
        the step starts from. Arrays are new only where something was restarted.
    """
    params, m = model.params, model.params.n_controls
    box = params.synergy.control_box
    p = x[:, :m]
    # Both tests weigh the same evidence. A stall restart happens only with a command, when the
    # push test is off, so the positions seen from the estimate before it serve both.
    located = feedback_positions(p, jacobian, feedback - g_p, r_f)
    stall, push = restarts
    if model.stall is not None and stall is not None:
        stall = condition_tracks(model.grids, stall, located)
        stall, moved, which = restart_on_reversal(model.stall, model.grids, stall, p, command)
        if np.any(which):
            x, commands = restarted_state(params, x, commands, moved, which)
            p = x[:, :m]
    if model.push is not None and push is not None:
        push, moved_to, restarted = push_restart(model.push, push, p, located, feedback, command, r_f, box)
        if np.any(restarted):
            x = x.copy()
            x[:, :m] = moved_to
            p = x[:, :m]
    return Restarts(stall, push), x, commands, p


def after_step(
    model: RestartModel, restarts: Restarts, p: FloatArray, command: FloatArray, box: Box
) -> Restarts:
    """Begin stall tracks where the command starts a coordinate moving (at ``p`` (B, M)) and move
    the free courses on by ``command`` (B, M)."""
    if model.stall is None or restarts.stall is None:
        return restarts
    stall = advance_tracks(model.grids, restarts.stall, p, command, box, model.params.dt)
    return restarts._replace(stall=stall)
