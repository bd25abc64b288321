"""The fault study's tasks: the paper's three-finger hand and the 20-joint hands.

:func:`paper_fault_task` runs :data:`~sshc.scenarios.faults.FAULTS` on the paper's ``fig5`` (grasp
metrics) and ``hold_noise`` (``drift_rms``, ``jitter_rms``) with the project's default tuning.
:func:`hand_fault_task` runs the same faults, adapted to a
:class:`~sshc.scenarios.hands.HandTask` by :func:`hand_fault_specs`, on the 20-joint ``grasp`` and
``hold_noise``; its controllers model the hand with the joint-limited map
(:class:`~sshc.synergy.limited.JointLimitedSynergy`) and the evaluation's tuning
(:data:`HAND_Q_P_SCALE`, ``R_f`` = noise variance), as ``sshc evaluate`` does. Adaptations to
radians and to the hand:

* spikes are :data:`HAND_SPIKE_RAD` = +2 rad (40 noise sd at 0.05 rad, beyond most joints' whole
  range): as gross an outlier as the paper's +5 at its sd 0.548;
* the dead joint is the first joint the grasp object stops (``INDEX_MCP`` in both hands), 1.5-3.5 s;
  the stuck sensor is ``RING_MCP`` (a free flexion joint), stuck from 1.0 s, during closure;
* G is NaN on coordinate 0 between path fractions 0.15 and 0.25 (crossed during closure, before
  the contact at 0.35; the hold posture lies outside it).
"""

from __future__ import annotations

from functools import partial

import numpy as np

from sshc.estimation.defaults import DEFAULT_Q_P_SCALE
from sshc.plants.hands import DEFAULT_NOISE_SD
from sshc.plants.kinematic import paper_hand
from sshc.scenarios import hands, paper
from sshc.scenarios.fault_study import FaultBase, FaultTask, FaultView
from sshc.scenarios.faults import (
    FAULTS,
    Blackout,
    CommandGlitches,
    CommandStop,
    DeadJoint,
    Dropouts,
    Fault,
    FaultSpec,
    NaNRegion,
    Spikes,
    StuckSensor,
)
from sshc.scenarios.hands import HAND_Q_P_SCALE, HandTask
from sshc.synergy.limited import JointLimitedSynergy
from sshc.synergy.linear import paper_synergy

__all__ = [
    "FREE_JOINT",
    "HAND_SPIKE_RAD",
    "NAN_PATH_FRACTIONS",
    "STUCK_JOINT",
    "hand_fault_specs",
    "hand_fault_task",
    "paper_fault_task",
]

#: Size of a feedback spike on the 20-joint hands, radians.
HAND_SPIKE_RAD = 2.0
#: The joint whose sensor sticks (``RING_MCP`` in both hands' joint orders).
STUCK_JOINT = 9
#: A free flexion joint the figures show besides the stopped one and the stuck one (``LITTLE_MCP``).
FREE_JOINT = 13
#: Path fractions between which G is NaN (on coordinate 0).
NAN_PATH_FRACTIONS = (0.15, 0.25)
#: Scenario ids of the plant-noise seeds, shared with the scenario studies (``reproduce``: fig5 1,
#: hold_noise 5; ``evaluate``: grasp 11, hold_noise 15), so the clean runs see their noise.
_PAPER_IDS = {"fig5": 1, "hold_noise": 5}
_HAND_IDS = {"grasp": 11, "hold_noise": 15}


def paper_fault_task() -> FaultTask:
    """The paper's hand: :data:`~sshc.scenarios.faults.FAULTS` on ``fig5`` and ``hold_noise``."""
    g = paper_synergy()

    def bases(hold_duration: float) -> tuple[FaultBase, ...]:
        return (
            FaultBase("fig5", paper.fig5(), paper.fig5_metrics, _PAPER_IDS["fig5"]),
            FaultBase(
                "hold_noise",
                paper.hold_noise(hold_duration),
                partial(paper.hold_noise_metrics, g=g),
                _PAPER_IDS["hold_noise"],
            ),
        )

    view = FaultView(
        joints=(0, 1, 2),
        labels=("middle", "index", "thumb"),
        references=paper.OBJECT_LIMITS.copy(),
        reference_label="object limit",
        ylabel="finger position",
        title="in the fig5 grasps",
        ylim=(-1.05, 1.2),
    )
    return FaultTask(
        "paper",
        g,
        lambda noise_sd: paper_hand(noise_sd=noise_sd),
        bases,
        FAULTS,
        float(np.sqrt(0.3)),
        DEFAULT_Q_P_SCALE,
        view,
    )


def hand_fault_specs(task: HandTask) -> tuple[FaultSpec, ...]:
    """The fault scenarios of :data:`~sshc.scenarios.faults.FAULTS` (same names, families and ids)
    adapted to ``task`` (see the module notes)."""
    a, b = (task.path(s)[0] for s in NAN_PATH_FRACTIONS)
    m = task.synergy.n_controls
    lower, upper = np.full(m, -np.inf), np.full(m, np.inf)
    lower[0], upper[0] = min(a, b), max(a, b)
    adapted: dict[str, Fault] = {
        "dropout_30pct": Dropouts(0.3),
        "blackout_200ms": Blackout(1.0, 0.2),
        "dead_joint_2s": DeadJoint(task.stopped_joints[0], 1.5, 2.0),
        "spikes_1pct": Spikes(0.01, HAND_SPIKE_RAD),
        "stuck_sensor": StuckSensor(STUCK_JOINT, 1.0),
        "command_glitches": CommandGlitches(),
        "command_stop_1s": CommandStop(1.0, 1.0),
        "g_nan_region": NaNRegion(tuple(lower.tolist()), tuple(upper.tolist())),
    }
    return tuple(FaultSpec(s.name, s.family, adapted[s.name], s.fault_id) for s in FAULTS)


def hand_fault_task(task: HandTask) -> FaultTask:
    """A 20-joint hand: the faults of :func:`hand_fault_specs` on ``grasp`` and ``hold_noise``."""

    def bases(hold_duration: float) -> tuple[FaultBase, ...]:
        return (
            FaultBase(
                "grasp", hands.grasp(task), partial(hands.grasp_metrics, task=task), _HAND_IDS["grasp"]
            ),
            FaultBase(
                "hold_noise",
                hands.hold_noise(task, hold_duration),
                partial(hands.hold_noise_metrics, task=task),
                _HAND_IDS["hold_noise"],
            ),
        )

    joints = (task.stopped_joints[0], STUCK_JOINT, FREE_JOINT)
    view = FaultView(
        joints=joints,
        labels=tuple(task.synergy.joint_names[j] for j in joints),
        references=task.contact,
        reference_label="object contact",
        ylabel="angle (rad)",
        title=f"{task.name}, grasp",
    )
    return FaultTask(
        task.name,
        JointLimitedSynergy(task.synergy),
        lambda noise_sd: task.plant(noise_sd=noise_sd),
        bases,
        hand_fault_specs(task),
        DEFAULT_NOISE_SD,
        HAND_Q_P_SCALE,
        view,
    )
