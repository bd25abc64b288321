"""The metrics of the physics-simulated grasp scenarios, from recorded runs.

Every time that never happened (a first contact, a return, a release) is NaN, never a sentinel.
Push scenarios are measured against the same run without the torque (same seed, same feedback
noise): retained fraction (along) and residual fraction (off) of the push's displacement 1 s later
(mean over 0.9-1.1 s after it ends). The release latency is the time until no long finger touches
the object (the thumb's own latency is reported apart: on the mounted slot object it can catch on
the far face while opening).
"""

from __future__ import annotations

import numpy as np

from sshc.sim.mpl_model import FINGERS
from sshc.sim.plant import PARTS
from sshc.sim.runs import GraspRun
from sshc.sim.scenarios import SCENARIOS, SimScenario
from sshc.sim.setups import HandSetup

__all__ = ["scenario_metrics"]


def _phase(run: GraspRun, hand: HandSetup, name: str) -> dict[str, float]:
    """Contact fraction per part, per-finger and total mismatch, grip force over phase ``name``."""
    a, b = run.phases[name]
    touching = run.touching()[a:b]
    err = np.abs(run.joint_command[a:b] - run.actual[a:b])
    out: dict[str, float] = {}
    for i, part in enumerate(PARTS):
        out[f"contact_{part}"] = float(touching[:, i].mean())
    for finger, joints in hand.finger_joints.items():
        out[f"mismatch_{finger}"] = float(err[:, list(joints)].mean())
    early = [j for f in hand.stopped_early for j in hand.finger_joints[f]]
    out["mismatch_stopped_early"] = float(err[:, early].mean())
    out["mismatch_all"] = float(err.mean())
    out["grip_force"] = float(np.abs(run.actuator_force[a:b]).sum(axis=1).mean())
    return {f"{name}_{k}": v for k, v in out.items()}


def _first_contacts(run: GraspRun) -> dict[str, float]:
    touching = run.touching()
    return {
        f"first_contact_s_{p}": (
            float(run.time[np.argmax(touching[:, i])]) if touching[:, i].any() else np.nan
        )
        for i, p in enumerate(PARTS)
    }


def scenario_metrics(
    run: GraspRun, hand: HandSetup, scenario: SimScenario, reference: GraspRun | None = None
) -> dict[str, float]:
    """The metrics of one run (and, for pushes, its no-push reference run)."""
    name = scenario.name
    if name == "pinch_full":
        return _phase(run, hand, "pinch_hold") | _phase(run, hand, "full_hold") | _first_contacts(run)
    if name == "pull":
        out = _phase(run, hand, "hold")
        a, b = run.phases["pull"]
        before = run.object_pos[a - 1]
        disp = np.linalg.norm(run.object_pos[a:b] - before, axis=1)
        out["pull_displacement_m"] = float(disp[-1])
        out["pull_max_displacement_m"] = float(disp.max())
        out["held"] = float(disp.max() < 0.01)
        out["pull_contact_fingers"] = float(run.touching()[b - 1, : len(FINGERS)].sum())
        return out | _first_contacts(run)
    if name in ("push_along", "push_off"):
        if reference is None or scenario.direction is None:
            raise ValueError("push metrics need the reference run and the push direction")
        a, b = run.phases["push"]
        shift = (run.actual - reference.actual) @ scenario.direction
        pushed = float(shift[b - 1])
        t_after = run.time - run.time[b - 1]
        late = min(1.1, float(t_after[-1]))  # 0.9-1.1 s after the push, or the last 0.2 s if shorter
        window = (t_after >= late - 0.2) & (t_after <= late)
        frac = float(shift[window].mean() / pushed) if pushed != 0 else float("nan")
        key = "retained_fraction" if name == "push_along" else "residual_fraction"
        settle = np.flatnonzero(np.abs(shift[b:]) <= 0.1 * abs(pushed))
        return {
            key: frac,
            "pushed_displacement_rad": pushed,
            "return_time_s": float(settle[0] * (run.time[1] - run.time[0])) if settle.size else np.nan,
        }
    if name == "release":
        out = _phase(run, hand, "hold")
        a, b = run.phases["open"]
        dt = float(run.time[1] - run.time[0])
        touching = run.touching()[a:b]
        long_fingers = [PARTS.index(f) for f in FINGERS if f != "thumb"]
        thumb = [PARTS.index("thumb")]
        for key, cols in (("release_latency_s", long_fingers), ("thumb_release_latency_s", thumb)):
            free = np.flatnonzero(~touching[:, cols].any(axis=1))
            out[key] = float((free[0] + 1) * dt) if free.size else np.nan
        return out
    raise ValueError(f"scenario: expected one of {SCENARIOS}, got {name!r}")
