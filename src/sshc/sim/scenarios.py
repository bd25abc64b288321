"""The grasp scenarios of the physics-simulated hands: commands, scene, events and phases.

Scenarios (all from the open hand at ``p = 0``, velocity commands only):

``pinch_full``
    The paper's Fig. 5 on the slot object: close along dimension 1 while extending the middle
    finger (``v_c2 < 0``) - a pinch with index and thumb - hold with a light closing command,
    then bring the middle finger in (``v_c2 > 0``) for the full grasp and hold again.
``pull``
    Power-grasp the cylinder (presented to the hand, let go when closing ends), hold, then pull
    it toward the fingertips with ``pull_force`` newtons for ``pull_s`` seconds.
``push_along`` / ``push_off``
    At a fixed half-closed posture (zero command), apply joint torques for ``push_s`` seconds
    along the synergy manifold (the tangent of dimension 1) or off it (its normal), then let go.
``release``
    Full grasp of the slot object, hold while still squeezing (``v_c1 > 0``) for ``squeeze_s``,
    then open.

Their metrics are in :mod:`sshc.sim.metrics`, the closed loop in :mod:`sshc.sim.runs`.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from sshc._validate import FloatArray
from sshc.scenarios.pushes import manifold_normal
from sshc.sim.mpl_model import ObjectSpec
from sshc.sim.setups import HandSetup, SimConfig
from sshc.synergy.base import SynergyMap

__all__ = ["SCENARIOS", "SimScenario", "build_scenario"]

SCENARIOS: tuple[str, ...] = ("pinch_full", "pull", "push_along", "push_off", "release")


@dataclass(frozen=True)
class SimScenario:
    """Commands ``(T, M)``, start position, scene, events and named phases (sample ranges)."""

    name: str
    commands: FloatArray
    start_position: FloatArray
    objects: tuple[ObjectSpec, ...]
    phases: dict[str, tuple[int, int]]
    let_go_at: int | None = None
    force: tuple[int, int, str, tuple[float, float, float]] | None = None
    torque: tuple[int, int, FloatArray] | None = None
    direction: FloatArray | None = None


def _velocity(v: Sequence[float], m: int) -> FloatArray:
    """``(v1, v2)`` as an M-vector: dimensions beyond 2 (the Shadow hand's thumb opposition) move
    with dimension 1."""
    out = np.full(m, float(v[0]))
    out[: min(m, len(v))] = np.asarray(v, dtype=np.float64)[:m]
    return out


def _segments(parts: Sequence[tuple[int, Sequence[float]]], m: int) -> tuple[FloatArray, list[int]]:
    rows = [np.tile(_velocity(v, m), (k, 1)) for k, v in parts]
    return np.concatenate(rows), [int(x) for x in np.cumsum([k for k, _ in parts])]


def _tangent(g: SynergyMap, p: FloatArray) -> FloatArray:
    col = np.asarray(g.jacobian(p), dtype=np.float64)[:, 0]
    return col / np.linalg.norm(col)


def build_scenario(name: str, hand: HandSetup, config: SimConfig) -> SimScenario:
    """The commands, scene and events of scenario ``name`` (one of :data:`SCENARIOS`) on ``hand``."""
    g, c, n = hand.synergy, config, config.n
    m = g.n_controls
    start = g.control_box.clip(np.zeros(m))
    close, hold = (c.closing_speed, 0.0), (c.hold_closing, 0.0)
    if name == "pinch_full":
        sep = c.separation_speed
        t_sep = max(1, round(1.0 / sep / c.dt))  # reach p2 = -1 at the separation speed
        cmds, ends = _segments(
            [
                (t_sep, (c.closing_speed, -sep)),
                (max(1, n(c.pinch_s) - t_sep), close),
                (n(c.hold_s), hold),
                (n(c.full_s), (c.hold_closing, 1.0)),
                (n(c.hold_s), hold),
            ],
            m,
        )
        phases = {"pinch_hold": (ends[1], ends[2]), "full_hold": (ends[3], ends[4])}
        return SimScenario(name, cmds, start, (hand.objects["slot"],), phases)
    if name == "pull":
        cmds, ends = _segments(
            [(n(hand.pull_close_s or c.pull_close_s), close), (n(c.hold_s * 0.6), hold), (n(c.pull_s), hold)],
            m,
        )
        phases = {"hold": (ends[0], ends[1]), "pull": (ends[1], ends[2])}
        force = tuple(float(c.pull_force * x) for x in hand.pull_direction)
        obj = hand.objects["cylinder"]
        return SimScenario(
            name,
            cmds,
            start,
            (obj,),
            phases,
            let_go_at=ends[0],
            force=(ends[1], ends[2] - ends[1], obj.name, (force[0], force[1], force[2])),
        )
    if name in ("push_along", "push_off"):
        p = g.check_position(np.resize(np.asarray(c.push_position, dtype=np.float64), m), "push_position")
        direction = _tangent(g, p) if name == "push_along" else manifold_normal(g, p)
        settle, push, after = n(0.5), n(c.push_s), n(c.after_push_s)
        cmds = np.zeros((settle + push + after, m))
        end = cmds.shape[0]
        phases = {"before": (0, settle), "push": (settle, settle + push), "after": (settle + push, end)}
        return SimScenario(
            name,
            cmds,
            p,
            (),
            phases,
            torque=(settle, push, c.push_torque * direction),
            direction=direction,
        )
    if name == "release":
        cmds, ends = _segments(
            [
                (n(c.pinch_s), close),
                (n(c.squeeze_s), hold),
                (n(c.hold_s * 1.5), (-c.open_speed, 0.0)),
            ],
            m,
        )
        phases = {"hold": (ends[0], ends[1]), "open": (ends[1], ends[2])}
        return SimScenario(name, cmds, start, (hand.objects["slot"],), phases)
    raise ValueError(f"scenario: expected one of {SCENARIOS}, got {name!r}")
