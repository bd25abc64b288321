"""Pushes along and off a synergy manifold, for any hand: directions, scenarios, metrics."""

from __future__ import annotations

import numpy as np

from sshc._validate import FloatArray
from sshc.scenarios.metrics import first_time, window_mean
from sshc.scenarios.simulate import Push, Scenario, Trajectory
from sshc.synergy.base import SynergyMap

__all__ = ["manifold_normal", "push_scenario", "retained_metrics", "without_push"]


def manifold_normal(g: SynergyMap, p: FloatArray) -> FloatArray:
    """A unit joint-space direction (N,) orthogonal to the synergy manifold at ``G(p)`` (N > M).

    The left singular vector of ``J = dG/dp`` after the M that span the tangent space, signed so
    that its largest entry is positive (deterministic).
    """
    if g.n_joints <= g.n_controls:
        raise ValueError(f"manifold_normal: needs N > M, got N={g.n_joints}, M={g.n_controls}")
    jac = np.asarray(g.jacobian(p), dtype=np.float64)
    u, _, _ = np.linalg.svd(jac)
    normal = u[:, g.n_controls]
    return normal / np.linalg.norm(normal) * np.sign(normal[np.argmax(np.abs(normal))])


def push_scenario(
    name: str,
    direction: FloatArray,
    size: float,
    start_position: FloatArray,
    *,
    start: float = 1.0,
    stop: float = 2.0,
    after: float = 2.0,
    dt: float = 0.02,
) -> Scenario:
    """Zero command at ``start_position``; from ``start`` to ``stop`` s the joints that
    ``direction`` (N,) moves are held displaced by ``size * direction``; then ``after`` s more."""
    n_controls = int(np.asarray(start_position).shape[0])
    commands = np.zeros((round((stop + after) / dt), n_controls))
    joints = tuple(int(j) for j in np.flatnonzero(np.abs(direction) > 1e-12))
    offsets = tuple(float(size * direction[j]) for j in joints)
    return Scenario(
        name,
        commands,
        np.array(start_position, dtype=float),
        pushes=(Push(start, stop, joints, offsets),),
        dt=dt,
    )


def without_push(scenario: Scenario) -> Scenario:
    """The same scenario with its pushes removed: the paired reference of a push trial."""
    return Scenario(
        scenario.name + "_reference",
        scenario.commands,
        scenario.start_position,
        scenario.contact,
        (),
        scenario.dt,
    )


def retained_metrics(
    traj: Trajectory, scenario: Scenario, direction: FloatArray, reference: Trajectory | None = None
) -> dict[str, float]:
    """Fraction of ``scenario``'s push along ``direction`` (unit, (N,)) still there 1 s after
    release (mean over 0.9-1.1 s), and the time after release until it is within 10 %.

    With ``reference``, the same run without the push (same seed, so the same feedback noise),
    the displacement is measured against it sample by sample: the noise-driven wander the two
    runs share cancels, and what is left is the push's own effect (exactly so for a linear
    closed loop). Without it, against the mean posture in the 0.2 s before the push.
    """
    push = scenario.pushes[0]
    size = float(np.linalg.norm(push.offsets))
    t = traj.time
    base = (
        window_mean(traj.actual, t, push.start - 0.2, push.start) if reference is None else reference.actual
    )
    along_dir = (traj.actual - base) @ direction / size
    after = window_mean(along_dir, t, push.stop + 0.9, push.stop + 1.1)
    settle = first_time(np.abs(along_dir) <= 0.1, t, push.stop)
    return {"fraction": float(after), "return_time_s": settle}
