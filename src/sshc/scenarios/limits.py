"""Joint limits and the edge of the control space in the loop.

The ROC tables of the MPL leave the MPL joint limits at their closed ends (see
:func:`sshc.synergy.mpl.joints_outside_limits`): closing Power Grasp, the index MCP is at its
85 degree limit well before ``p = 1``. The eigengrasp spaces' amplitude boxes are wider than the
joint ranges, so every eigengrasp direction meets joint limits inside its box. :func:`limit_push`
closes the free hand (no object) along the grasp path, keeps commanding closure 2 s after the
path's closed end, so that G's output is clipped at the joint limits and the command pushes p
against (and, unconstrained, past) the edge of its box, and then reverses.

What happens there (measured by :func:`limit_metrics` in the ``limits`` scenario of
``sshc evaluate``, asserted in the tests):

- ``sshc`` (the evaluation's default: measurement model
  :class:`~sshc.synergy.limited.JointLimitedSynergy`, ``clip_output`` and ``constrain_to_box`` on):
  the joint command never leaves the limits (``command_excess`` 0) and a joint at its limit stops
  informing the estimate, so the limit is not mistaken for an object. The estimate follows the
  command to the box edge and stays on it (``box_excess`` 0); the covariance stays bounded. On
  reversal the hand opens, but 0.05-0.1 s later than the integrator: the velocity slots still hold
  the closing command that the box clipped away (at most ``L dt |v_c|`` of position), and they must
  turn before the output leaves the edge. The hand is back open afterwards (``reopen_error`` at
  the noise level).
- ``sshc_raw_model`` (raw G as the measurement model): joints held at their limits read as an
  object; the estimate stops short of the closed end and, where another coordinate can explain the
  limited joints, escapes into it, so the hand does not reopen when the command reverses.
- ``sshc_unconstrained`` (``constrain_to_box=False``): once every joint that observes a coordinate is
  at a limit or flat, the estimate integrates the command past the edge of the box (``box_excess``
  about 1) and the reversal must first unwind it: the hand opens late or not at all in the window.
"""

from __future__ import annotations

import numpy as np

from sshc._validate import FloatArray
from sshc.scenarios.hands import CLOSING_RATE, DT, RELEASE_DISTANCE, HandTask
from sshc.scenarios.metrics import first_time, schedule, window_mean
from sshc.scenarios.simulate import Scenario, Trajectory

__all__ = [
    "LIMIT_OVERPUSH_S",
    "box_excess",
    "limit_metrics",
    "limit_push",
    "limit_reversal",
    "pushed_path_end",
]

#: How long the closing command keeps pushing after the path's closed end, s.
LIMIT_OVERPUSH_S = 2.0
_START = 0.2
_SETTLE = 1.0
_AT_LIMIT = 1e-6


def limit_reversal() -> float:
    """Time of the reversal in :func:`limit_push`, s."""
    return _START + 1.0 / CLOSING_RATE + LIMIT_OVERPUSH_S


def pushed_path_end(task: HandTask) -> float:
    """Where on the (extended) closing path the box stops a command integrated up to the reversal."""
    s_end = (limit_reversal() - _START) * CLOSING_RATE
    v, box = task.path_velocity, task.synergy.control_box
    moving = v != 0.0
    room = np.where(v > 0, box.upper - task.open_position, box.lower - task.open_position)[moving] / v[moving]
    return float(min(s_end, np.min(room)))


def limit_push(task: HandTask) -> Scenario:
    """No object; close along the path at :data:`~sshc.scenarios.hands.CLOSING_RATE` for the whole
    path and :data:`LIMIT_OVERPUSH_S` s more, then reverse for as long as it takes a command that
    stopped at the box edge (:func:`pushed_path_end`) to come back to the open hand, then 1 s of
    zero command."""
    reverse = limit_reversal()
    back = reverse + pushed_path_end(task) / CLOSING_RATE
    v = CLOSING_RATE * task.path_velocity
    commands = schedule(
        round((back + _SETTLE) / DT),
        task.synergy.n_controls,
        DT,
        [(_START, reverse, tuple(v)), (reverse, back, tuple(-v))],
    )
    return Scenario("limits", commands, task.open_position.copy(), dt=DT)


def box_excess(task: HandTask, position: FloatArray) -> FloatArray:
    """How far each control-space position ``(T, M)`` lies outside the box (max over coordinates),
    shape ``(T,)``; 0 inside."""
    box = task.synergy.control_box
    out = np.maximum(position - box.upper, box.lower - position)
    return np.asarray(np.maximum(out, 0.0).max(axis=1))


def limit_metrics(traj: Trajectory, task: HandTask) -> dict[str, float]:
    """Wind-up and recovery at the joint limits and the box edge.

    ``box_excess``: largest excursion of the controller's position outside the control box;
    ``command_excess``: largest joint command outside the joint limits, rad; ``limited_joints``:
    joints at a limit at the reversal; ``path_at_reversal``: the controller position projected on
    the closing path (1 = closed end, > 1 beyond it); ``limit_latency_s``: seconds after the
    reversal until the joints at a limit are on average 0.05 rad off it (NaN if none was);
    ``reopen_error``: RMS distance of the hand from its open posture over the last 0.5 s, rad.
    """
    g, t = task.synergy, traj.time
    lim = g.joint_limits
    reverse = limit_reversal()
    k = int(np.flatnonzero(t < reverse - 1e-9)[-1])
    q = traj.actual[k]
    at_upper = q >= lim.upper - _AT_LIMIT
    at_lower = q <= lim.lower + _AT_LIMIT
    start = traj.actual[0]
    newly = (at_upper | at_lower) & ~((start >= lim.upper - _AT_LIMIT) | (start <= lim.lower + _AT_LIMIT))
    if np.any(newly):
        off_limit = np.where(at_upper, lim.upper - traj.actual, traj.actual - lim.lower)[:, newly]
        latency = first_time(off_limit.mean(axis=1) >= RELEASE_DISTANCE, t, reverse)
    else:
        latency = float("nan")
    v = task.path_velocity
    along = float((traj.position[k] - task.open_position) @ v / (v @ v))
    over = np.maximum(traj.joint_command - lim.upper, lim.lower - traj.joint_command)
    q_open = lim.clip(np.asarray(g(task.open_position)))
    end = window_mean(traj.actual, t, t[-1] - 0.5 + DT / 2, t[-1] + DT)
    return {
        "box_excess": float(box_excess(task, traj.position).max()),
        "command_excess": float(max(0.0, over.max())),
        "limited_joints": float(np.count_nonzero(newly)),
        "path_at_reversal": along,
        "limit_latency_s": latency,
        "reopen_error": float(np.sqrt(np.mean((end - q_open) ** 2))),
    }
