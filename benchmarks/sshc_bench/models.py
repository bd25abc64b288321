"""What the benchmark steps: the sizes, their parameters, the input streams and the controllers.

The sizes are those of the project's earlier benchmark: the paper's hand (``M = 2``, ``N = 3``), a
Modular Prosthetic Limb sized map (``M = 3``, ``N = 20``), a large one (``M = 10``, ``N = 22``)
the paper's hand with control delays ``d_c`` of 3, 10, 25 and 50 samples, and the MPL's 20 joints
through two of MiniVIE's ROC grasps (``roc``: a nonlinear map, seen through the joint limits, as
the runtime drives it). The paper-sized rows use the paper's map
(:func:`sshc.synergy.linear.paper_synergy`); ``mpl`` and ``large`` a seeded random linear map.
All use the project's default tuning, at the paper's feedback noise variance 0.3, except ``roc``,
at a joint encoder's (sd 0.02 rad).

The inputs are synthetic and realistic: the user commands a smooth back-and-forth motion across
the control box (the hand closing and opening, with reversals), the hand follows it inside the
box, and the feedback is ``G(p)`` of where the hand was ``d_f + d_c`` samples ago plus Gaussian
noise of the filter's own variance. At rest the command is zero and the feedback is noise around
a fixed posture.

Every controller is built by :func:`make_controller` or :func:`make_batch` (one place).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any, NamedTuple

import numpy as np

from sshc._validate import FloatArray
from sshc.controllers.sshc import BatchedSSHC, SSHController, default_features
from sshc.estimation.defaults import default_params
from sshc.estimation.model import SSHCParams
from sshc.synergy.base import Box
from sshc.synergy.builtin import builtin_roc_synergy
from sshc.synergy.limited import JointLimitedSynergy
from sshc.synergy.linear import LinearSynergy, paper_synergy

__all__ = [
    "FEEDBACK_VARIANCE",
    "ROC_FEEDBACK_VARIANCE",
    "ROC_GRASPS",
    "SIZES",
    "Streams",
    "describe_inputs",
    "make_batch",
    "make_controller",
    "make_params",
    "motion_stream",
    "rest_lead",
    "rest_position",
    "rest_stream",
]

#: name -> (M, N, d_f, d_c)
SIZES: dict[str, tuple[int, int, int, int]] = {
    "paper": (2, 3, 1, 3),
    "mpl": (3, 20, 1, 3),
    "large": (10, 22, 1, 3),
    "delay_dc3": (2, 3, 1, 3),
    "delay_dc10": (2, 3, 1, 10),
    "delay_dc25": (2, 3, 1, 25),
    "delay_dc50": (2, 3, 1, 50),
    "roc": (2, 20, 1, 3),
}
#: The paper's feedback noise variance (its N(0, 0.3) read as a variance).
FEEDBACK_VARIANCE = 0.3
#: The ``roc`` size's: a joint encoder's noise, sd 0.02 rad.
ROC_FEEDBACK_VARIANCE = 0.02**2
#: The grasps of the ``roc`` size.
ROC_GRASPS = ("Power Grasp", "Tip Grasp")
#: Seconds of zero command before a controller's steps at rest are timed (the push restart's test
#: runs only at rest and needs the servo to have settled; past a second it does its full work).
REST_SECONDS = 1.0
#: Period range (s) of the commanded back-and-forth motion, one period per control coordinate.
PERIODS = (1.6, 2.4)


class Streams(NamedTuple):
    """Time-major inputs of one or B controllers: feedback ``(T, [B,] N)``, command ``(T, [B,] M)``."""

    feedback: FloatArray
    command: FloatArray


def make_params(name: str, seed: int) -> SSHCParams:
    """The default SSHC parameters of size ``name`` (a key of :data:`SIZES`).

    Paper-sized rows (``M = 2``, ``N = 3``) use the paper's map, ``roc`` the MPL's ROC grasps
    :data:`ROC_GRASPS` through the joint limits; the others a random linear map
    ``q0 + W p`` (``q0 ~ N(0, 0.3^2)``, ``W ~ N(0, 0.5^2)``) on the box ``[-1, 1]^M`` with joint
    limits ``[-3, 3]``, drawn from ``seed``.
    """
    if name not in SIZES:
        raise ValueError(f"size: unknown {name!r}; choose from {', '.join(SIZES)}")
    m, n, d_f, d_c = SIZES[name]
    if name == "roc":
        roc = JointLimitedSynergy(builtin_roc_synergy(ROC_GRASPS))
        return default_params(roc, feedback_variance=ROC_FEEDBACK_VARIANCE, d_f=d_f, d_c=d_c)
    if (m, n) == (2, 3):
        synergy = paper_synergy()
    else:
        rng = np.random.default_rng(seed)
        synergy = LinearSynergy(
            rng.normal(scale=0.3, size=n),
            rng.normal(scale=0.5, size=(n, m)),
            Box.uniform(m, -1.0, 1.0),
            Box.uniform(n, -3.0, 3.0),
        )
    return default_params(synergy, feedback_variance=FEEDBACK_VARIANCE, d_f=d_f, d_c=d_c)


def make_controller(params: SSHCParams, *, default: bool, only: str | None = None) -> SSHController:
    """The project's default controller (``default=True``) or the paper's filter alone; with
    ``only`` (a feature's name), the filter with that one of the default features."""
    if only is not None:
        chosen = tuple(f for f in default_features() if f.name == only)
        if not chosen:
            raise ValueError(f"only: no default feature named {only!r}")
        return SSHController(params, features=chosen)
    return SSHController(params, features=default_features() if default else ())


def make_batch(params: SSHCParams, size: int, *, default: bool) -> BatchedSSHC:
    """``size`` members of :func:`make_controller`'s controller, stepped together."""
    return BatchedSSHC(params, size, features=default_features() if default else ())


def rest_lead(params: SSHCParams) -> int:
    """Samples of zero command stepped, untimed, before the first step timed at rest (> 1 s)."""
    return math.ceil(REST_SECONDS / params.dt) + 5


def rest_position(params: SSHCParams) -> FloatArray:
    """The posture the hand rests at: a quarter of the way into the box, ``(M,)``."""
    box = params.synergy.control_box
    return np.asarray(box.lower + 0.25 * (box.upper - box.lower), dtype=np.float64)


def _feedback(
    params: SSHCParams, positions: FloatArray, rng: np.random.Generator, *, limited: bool = False
) -> FloatArray:
    """``G(p)`` of ``positions`` ``(..., M)`` (``limited``: clipped to the joint limits, where a
    real hand's joints stop) plus the filter's feedback noise, ``(..., N)``."""
    g = params.synergy
    q = g.evaluate_batch(positions.reshape(-1, params.n_controls)).reshape(*positions.shape[:-1], -1)
    if limited:
        q = np.clip(q, g.joint_limits.lower, g.joint_limits.upper)
    sd = np.sqrt(np.diag(params.r_f))
    return np.asarray(q + sd * rng.standard_normal(q.shape), dtype=np.float64)


def motion_stream(
    params: SSHCParams, steps: int, rng: np.random.Generator, batch: int | None = None
) -> Streams:
    """A commanded back-and-forth motion across the box and the feedback it produces.

    Coordinate ``i`` is commanded ``v_i(t) = s_i A_i sin(2 pi t / T_i + phi_i)`` plus 5 % noise,
    with ``T_i`` in :data:`PERIODS`, a random sign ``s_i`` and an amplitude for which half a
    period sweeps the width of the box. The hand's position is the command's integral kept inside
    the box, starting where the controllers start (the box's clip of 0); the feedback at sample k
    shows the position of sample ``k - d_f - d_c``. ``batch`` draws B independent streams
    (leading axes ``(T, B, ...)``).
    """
    m = params.n_controls
    box = params.synergy.control_box
    width = box.upper - box.lower
    shape = (1,) if batch is None else (batch,)
    t = np.arange(steps)[:, None, None] * params.dt
    period = rng.uniform(*PERIODS, size=(*shape, m))
    phase = rng.uniform(0.0, 0.5 * np.pi, size=(*shape, m))
    sign = rng.choice(np.array([-1.0, 1.0]), size=(*shape, m))
    amplitude = np.pi * width / period
    command = sign * amplitude * np.sin(2.0 * np.pi * t / period + phase)
    command = command + 0.05 * amplitude * rng.standard_normal(command.shape)
    position = np.empty_like(command)
    p = np.broadcast_to(box.clip(np.zeros(m)), (*shape, m)).copy()
    for k in range(steps):
        p = box.clip(p + params.dt * command[k])
        position[k] = p
    seen = position[np.maximum(np.arange(steps) - (params.d_f + params.d_c), 0)]
    feedback = _feedback(params, seen, rng)
    if batch is None:
        return Streams(feedback[:, 0], command[:, 0])
    return Streams(feedback, command)


def rest_stream(
    params: SSHCParams, steps: int, rng: np.random.Generator, batch: int | None = None
) -> Streams:
    """Zero command and noisy feedback around ``G`` of :func:`rest_position`, the resting hand's
    joints within their limits (on the paper's hand one joint of ``G`` lies beyond its limit there;
    leading axes as above)."""
    shape: Sequence[int] = (steps,) if batch is None else (steps, batch)
    position = np.broadcast_to(rest_position(params), (*shape, params.n_controls))
    feedback = _feedback(params, np.array(position), rng, limited=True)
    return Streams(feedback, np.zeros((*shape, params.n_controls)))


def describe_inputs() -> dict[str, Any]:
    """The input model, for the JSON record."""
    return {
        "feedback_variance": FEEDBACK_VARIANCE,
        "roc_feedback_variance": ROC_FEEDBACK_VARIANCE,
        "motion": "back-and-forth command across the control box, periods "
        f"{PERIODS[0]}-{PERIODS[1]} s; feedback G(p[k-d_f-d_c]) + noise",
        "rest": f"zero command, feedback G(p_rest) + noise, timed after > {REST_SECONDS} s at rest",
    }
