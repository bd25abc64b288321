"""The paper's experiment (Section II-B, Fig. 5) and the scenarios that test each of its claims.

Every builder returns a :class:`~sshc.scenarios.simulate.Scenario` for the paper's three-finger
hand, and every ``*_metrics`` function turns a recorded trajectory into named metrics. Finger
order is ``(middle, index, thumb)``; positions are in the hand's units ([-1, 1]).
"""

from __future__ import annotations

import numpy as np

from sshc._validate import FloatArray
from sshc.scenarios.metrics import first_time, rms, schedule, window, window_mean
from sshc.scenarios.pushes import manifold_normal, push_scenario
from sshc.scenarios.simulate import Scenario, Trajectory
from sshc.synergy.base import SynergyMap
from sshc.synergy.inverse import least_squares_inverse

__all__ = [
    "OBJECT_LIMITS",
    "OPEN_HAND",
    "RELEASE_HOLD_TIMES",
    "along",
    "fig5",
    "fig5_metrics",
    "free",
    "free_metrics",
    "hold_noise",
    "hold_noise_metrics",
    "off",
    "release",
    "release_latency",
    "released_before_reversal",
]

DT = 0.02
OPEN_HAND = np.array([1.0, 1.0, -1.0])
#: The slot object of Fig. 1: where middle, index and thumb stop when closing.
OBJECT_LIMITS = np.array([0.6, 0.1, -0.1])
#: The posture of the push and hold scenarios, ``G = (0.6, 0.25, -0.25)``: index and thumb
#: three quarters closed, the middle finger held back at 0.6. It lies inside the control box
#: and the joint limits with room on every side (the pushes below stay at least 0.1 from every
#: edge), so that noise and pushes can move the hand either way without meeting a constraint.
HALF_CLOSED = np.array([0.75, -0.35])
RELEASE_HOLD_TIMES = (0.5, 1.0, 2.0, 4.0)

# Fig. 5 timeline, seconds: pinch trial 0-7 s, full-grasp trial 7-12 s.
PINCH_HOLD = (3.5, 5.5)
FULL_HOLD = (10.0, 11.0)
TRIAL_ENDS = (7.0, 12.0)
#: The light closing command a user keeps up while holding an object (control units / s).
GRIP = 0.05


def _steps(duration: float) -> int:
    return round(duration / DT)


def fig5() -> Scenario:
    """Pinch (0-7 s: v_c1 closes, negative v_c2 keeps the middle finger away), then a full grasp
    (7-12 s: v_c1 only), each trial opening again at its end; slot object in place."""
    commands = schedule(
        _steps(12.0),
        2,
        DT,
        [
            (0.5, 2.5, (0.5, -0.4)),  # pinch: index and thumb reach the object at p1 = 0.9
            (2.5, 5.5, (GRIP, -GRIP)),  # hold: a light squeeze, the middle finger kept away
            (5.5, 6.5, (-1.5, 1.1)),  # open
            (7.5, 9.5, (0.55, 0.0)),  # full grasp: middle meets the object first
            (9.5, 11.0, (GRIP, 0.0)),  # hold: a light squeeze
            (11.0, 11.8, (-1.8, 0.0)),  # open
        ],
    )
    return Scenario("fig5", commands, np.zeros(2), contact=OBJECT_LIMITS.copy(), dt=DT)


def fig5_metrics(traj: Trajectory) -> dict[str, float]:
    """Hold postures, hold mismatch, the middle finger's mismatch in the full grasp, reopen error."""
    t = traj.time
    pinch = window_mean(traj.actual, t, *PINCH_HOLD)
    full = window_mean(traj.actual, t, *FULL_HOLD)
    hold = np.logical_or(window(t, *PINCH_HOLD), window(t, *FULL_HOLD))
    mismatch = np.abs(traj.joint_command - traj.actual)
    ends = [int(np.flatnonzero(t < end - 1e-9)[-1]) for end in TRIAL_ENDS]
    reopen = max(float(np.linalg.norm(traj.actual[k] - OPEN_HAND)) for k in ends)
    out = {f"pinch_{f}": float(pinch[i]) for i, f in enumerate(("middle", "index", "thumb"))}
    out |= {f"full_{f}": float(full[i]) for i, f in enumerate(("middle", "index", "thumb"))}
    out["hold_mismatch"] = float(mismatch[hold].mean())
    out["full_middle_mismatch"] = float(mismatch[window(t, *FULL_HOLD), 0].mean())
    out["reopen_error"] = reopen
    return out


def _release_reversal(hold_s: float, speed: float = 0.5) -> float:
    # v_c1 starts at 0.2 s; the index meets the object at p1 = 0.9.
    return 0.2 + 0.9 / speed + hold_s


def release(hold_s: float, speed: float = 0.5) -> Scenario:
    """Close onto the object with v_c1, keep commanding closure ``hold_s`` s after contact, then
    reverse at the same speed."""
    reverse = _release_reversal(hold_s, speed)
    commands = schedule(
        _steps(reverse + 1.5), 2, DT, [(0.2, reverse, (speed, 0.0)), (reverse, reverse + 1.5, (-speed, 0.0))]
    )
    return Scenario(f"release_{hold_s:g}", commands, np.zeros(2), contact=OBJECT_LIMITS.copy(), dt=DT)


def release_latency(traj: Trajectory, hold_s: float, speed: float = 0.5) -> float:
    """Seconds from the reversal until the index finger is 0.05 off the object."""
    off_object = traj.actual[:, 1] >= OBJECT_LIMITS[1] + 0.05
    return first_time(off_object, traj.time, _release_reversal(hold_s, speed))


def released_before_reversal(traj: Trajectory, hold_s: float, speed: float = 0.5) -> float:
    """1.0 if the index finger had already left the object in the sample before the reversal,
    else 0.0: the hand was not holding what the user kept closing on (a release latency of 0 then
    says nothing about releasing)."""
    k = int(np.searchsorted(traj.time, _release_reversal(hold_s, speed) - 1e-9))
    return float(traj.actual[k - 1, 1] > OBJECT_LIMITS[1] + 1e-6)


PUSH_SIZE = 0.3


def push_direction_along() -> FloatArray:
    """The middle finger alone, pushed open: inside the manifold (control dimension 2)."""
    return np.array([1.0, 0.0, 0.0])


def along() -> Scenario:
    """Zero command at :data:`HALF_CLOSED`, the middle finger pushed open by 0.3 for 1 s (1-2 s),
    then released; 2 s more."""
    return push_scenario("along", push_direction_along(), PUSH_SIZE, HALF_CLOSED, dt=DT)


def off(g: SynergyMap) -> Scenario:
    """As :func:`along`, but the push is along the manifold's normal at the half-closed hand:
    for the paper's map ``(0, 1, 1)/sqrt(2)``, index and thumb displaced together the same way
    (the pinch point moves while the aperture between them stays)."""
    return push_scenario("off", manifold_normal(g, HALF_CLOSED), PUSH_SIZE, HALF_CLOSED, dt=DT)


def hold_noise(duration: float = 10.0) -> Scenario:
    """Zero command for ``duration`` s, hand half closed, no object: only feedback noise moves it."""
    return Scenario("hold_noise", np.zeros((_steps(duration), 2)), HALF_CLOSED.copy(), dt=DT)


def hold_noise_metrics(traj: Trajectory, g: SynergyMap) -> dict[str, float]:
    """``drift_rms``: RMS of the actual positions' deviation from the start posture;
    ``jitter_rms``: RMS of the sample-to-sample change of the joint command."""
    return {
        "drift_rms": rms(traj.actual - g(HALF_CLOSED)),
        "jitter_rms": rms(np.diff(traj.joint_command, axis=0)),
    }


FREE_SPEED, FREE_START, FREE_STOP, FREE_STEADY = 0.3, 0.5, 3.5, (1.5, 3.5)


def free() -> Scenario:
    """No object, constant v_c1 = 0.3 /s from the open hand for 3 s."""
    commands = schedule(_steps(4.0), 2, DT, [(FREE_START, FREE_STOP, (FREE_SPEED, 0.0))])
    return Scenario("free", commands, np.zeros(2), dt=DT)


def free_metrics(traj: Trajectory, g: SynergyMap) -> dict[str, float]:
    """Relative steady-state error of the actual control-space velocity along dimension 1, and
    the lag of the actual position behind the ideal integral of the command, s."""
    t = traj.time
    mask = window(t, *FREE_STEADY)
    p_actual = np.array([least_squares_inverse(g, q, np.zeros(2))[0] for q in traj.actual[mask]])
    slope = float(np.polyfit(t[mask], p_actual, 1)[0])
    ideal = FREE_SPEED * (t[mask] - FREE_START)
    return {
        "velocity_error": abs(slope - FREE_SPEED) / FREE_SPEED,
        "lag_s": float(np.mean(ideal - p_actual) / FREE_SPEED),
    }
