"""The SSHC as a fault-tolerant real-time controller: bad sensors, bad commands and bad numbers.

:class:`SafeSSHController` meets the :class:`~sshc.controllers.base.Controller` protocol. Around
the pure :func:`~sshc.estimation.robust.robust_step` it

* screens every input: wrong shapes or non-numeric values raise ``ValueError`` naming the input;
  non-finite feedback, feedback further than ``feedback_margin`` outside the joint limits,
  joints declared dead and (optionally) stuck sensors are left out of the update;
* screens every command component: NaN (or ``None``) is missing, +-inf and values beyond
  ``max_command`` are rejected; neither is ever integrated (the row is dropped, so the velocity
  belief keeps its last value for at most the watchdog time);
* runs a watchdog per command component: after ``watchdog_s`` without a valid value the
  component is taken as zero, and the motion still planned ahead of the hand (the ``d_c + 1``
  newest velocity slots) is cancelled. When every component has timed out the controller holds:
  the estimate is moved so that the output is the position commanded ``d_c + 1`` samples ago
  (where the servo has brought the hand, in the model's terms), with no planned motion, and the
  feedback no longer moves it, so noise cannot walk the hand while nobody commands it. A valid
  command ends the hold at once and the filter goes on from there;
* guards the output: the joint command is always finite and clipped to the joint limits; if G
  raises or returns non-finite values the last safe output is held and the fault recorded.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import ArrayLike

from sshc._validate import FloatArray, as_nonnegative_int, as_positive
from sshc.controllers.base import start_position
from sshc.estimation.ekf import GaussianState, SSHCState, initial_state, joint_command, output_position
from sshc.estimation.model import SSHCParams
from sshc.estimation.robust import (
    RobustSettings,
    RobustState,
    UpdateDiagnostics,
    robust_initial_state,
    robust_step,
)

__all__ = ["SafeDiagnostics", "SafeSSHController", "SafeSettings"]


@dataclass(frozen=True)
class SafeSettings:
    """Immutable settings of :class:`SafeSSHController`.

    Parameters
    ----------
    robust : RobustSettings
        Gating and factorisation settings of the estimator.
    watchdog_s : float
        Seconds without a valid value after which a command component is taken as zero.
    max_command : float
        Largest plausible command velocity magnitude, control-space units per second.
    feedback_margin : float
        Readings further than this outside the joint limits are discarded as impossible.
    stuck_samples : int or None
        A joint whose reading repeats bit for bit this many samples in a row is left out until
        it changes. A sensor with analogue noise never repeats exactly; leave ``None`` (off) for
        noise-free or coarsely quantised sensors.
    """

    robust: RobustSettings = field(default_factory=RobustSettings)
    watchdog_s: float = 0.1
    max_command: float = 10.0
    feedback_margin: float = 10.0
    stuck_samples: int | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.robust, RobustSettings):
            raise ValueError(f"robust: expected RobustSettings, got {type(self.robust).__name__}")
        as_positive("watchdog_s", self.watchdog_s)
        as_positive("max_command", self.max_command)
        as_positive("feedback_margin", self.feedback_margin)
        if self.stuck_samples is not None and as_nonnegative_int("stuck_samples", self.stuck_samples) < 2:
            raise ValueError("stuck_samples: must be >= 2 or None")


class SafeDiagnostics(NamedTuple):
    """What one :meth:`SafeSSHController.step` saw and did (joint/component indices as tuples)."""

    update: UpdateDiagnostics
    feedback_rejected: tuple[int, ...] = ()
    stuck_joints: tuple[int, ...] = ()
    dead_joints: tuple[int, ...] = ()
    commands_missing: tuple[int, ...] = ()
    commands_rejected: tuple[int, ...] = ()
    watchdog: tuple[int, ...] = ()
    hold: bool = False
    output_fault: str = ""
    estimator_fault: str = ""


_COUNTERS = (
    "steps",
    "feedback_missing",
    "feedback_rejected",
    "stuck_samples",
    "joints_gated",
    "joints_weighted",
    "joints_readmitted",
    "blocks_gated",
    "nis_over_threshold",
    "commands_missing",
    "commands_rejected",
    "watchdog_steps",
    "watchdog_trips",
    "hold_steps",
    "output_faults",
    "estimator_faults",
    "model_faults",
    "jitter_events",
    "updates_skipped",
    "covariance_repairs",
)


def _vector(name: str, value: ArrayLike | None, size: int) -> FloatArray:
    """``value`` as a float64 ``(size,)`` copy (``None``: all NaN); wrong shape or type raises."""
    if value is None:
        return np.full(size, np.nan)
    try:
        arr = np.array(value, dtype=np.float64)
    except (TypeError, ValueError, OverflowError) as exc:
        raise ValueError(
            f"{name}: expected a numeric vector of length {size}, got {type(value).__name__}"
        ) from exc
    if arr.shape != (size,):
        raise ValueError(f"{name}: expected shape ({size},), got {arr.shape}")
    return arr


class SafeSSHController:
    """The SSHC with missing-data handling, gating, a command watchdog and a guarded output.

    Parameters
    ----------
    params : SSHCParams
        The filter's model (validated when it was built: shapes, SPD covariances, delays, dt, G's
        output size).
    settings : SafeSettings
    initial_variance : float
        Diagonal of the initial covariance.

    Raises
    ------
    ValueError
        If an argument has the wrong type, or G is not finite at the reset position.
    """

    name = "sshc_safe"

    def __init__(
        self, params: SSHCParams, settings: SafeSettings | None = None, *, initial_variance: float = 1e-4
    ) -> None:
        if not isinstance(params, SSHCParams):
            raise ValueError(f"params: expected SSHCParams, got {type(params).__name__}")
        settings = SafeSettings() if settings is None else settings
        if not isinstance(settings, SafeSettings):
            raise ValueError(f"settings: expected SafeSettings, got {type(settings).__name__}")
        self.params = params
        self.settings = settings
        self.synergy = params.synergy
        self.initial_variance = as_positive("initial_variance", initial_variance)
        self._watchdog_steps = max(1, math.ceil(settings.watchdog_s / params.dt - 1e-9))
        limits = self.synergy.joint_limits
        self._lower = np.nan_to_num(limits.lower - settings.feedback_margin, neginf=-np.inf)
        self._upper = np.nan_to_num(limits.upper + settings.feedback_margin, posinf=np.inf)
        self._alive = np.ones(params.n_joints, dtype=bool)
        self.reset()

    # -- lifecycle -------------------------------------------------------------------------
    def reset(self, position: ArrayLike | None = None) -> None:
        """Start at rest at ``position`` (M,) (the box's clip of 0 if None); counters restart."""
        p0 = start_position(self.synergy, position)
        v = self.initial_variance
        base = initial_state(self.params, p0, position_variance=v, velocity_variance=v)
        self._state: RobustState = robust_initial_state(self.params, base)
        out = self._guarded_output(base.belief.x)
        if isinstance(out, str):
            raise ValueError(f"position: G is not usable at the reset position {p0.tolist()} ({out})")
        self._output, self._position = out
        m, n = self.params.n_controls, self.params.n_joints
        self._since_valid = np.zeros(m, dtype=np.int64)
        self._timed_out = np.zeros(m, dtype=bool)
        self._last_reading = np.full(n, np.nan)
        self._repeats = np.zeros(n, dtype=np.int64)
        self._counts = dict.fromkeys(_COUNTERS, 0)
        self._nis_sum, self._nis_n = 0.0, 0
        self._last: SafeDiagnostics | None = None
        self._holding = False
        # Positions behind the last d_c + 1 outputs: when the hold starts, the output of d_c + 1
        # samples before is where the servo's delay (the model's d_c + 1 samples) has the hand.
        self._recent: deque[FloatArray] = deque([self._position.copy()], maxlen=self.params.d_c + 1)

    def declare_dead(self, joints: ArrayLike) -> None:
        """Leave the sensors of ``joints`` out of every update until :meth:`declare_alive`."""
        self._alive[self._joint_indices(joints)] = False

    def declare_alive(self, joints: ArrayLike) -> None:
        """Read the sensors of ``joints`` again."""
        self._alive[self._joint_indices(joints)] = True

    def _joint_indices(self, joints: ArrayLike) -> np.ndarray:
        idx = np.atleast_1d(np.asarray(joints))
        if idx.dtype.kind not in "iu" or np.any(idx < 0) or np.any(idx >= self.params.n_joints):
            raise ValueError(f"joints: expected indices in 0..{self.params.n_joints - 1}, got {idx.tolist()}")
        return idx

    # -- read-outs -------------------------------------------------------------------------
    @property
    def state(self) -> RobustState:
        """The estimator's state after the last step."""
        return self._state

    @property
    def position(self) -> FloatArray:
        """The control-space position (M,) behind the last joint command."""
        return self._position.copy()

    @property
    def dead_joints(self) -> tuple[int, ...]:
        return tuple(int(i) for i in np.flatnonzero(~self._alive))

    @property
    def diagnostics(self) -> SafeDiagnostics | None:
        """The last step's :class:`SafeDiagnostics` (None before the first step)."""
        return self._last

    def summary(self) -> dict[str, float]:
        """Counts since :meth:`reset` (see ``_COUNTERS``), each also as ``*_rate`` per step, and
        ``nis_mean`` over the steps with feedback."""
        steps = self._counts["steps"]
        out: dict[str, float] = {k: float(v) for k, v in self._counts.items()}
        out |= {f"{k}_rate": (v / steps if steps else 0.0) for k, v in self._counts.items() if k != "steps"}
        out["nis_mean"] = self._nis_sum / self._nis_n if self._nis_n else float("nan")
        return out

    # -- the step --------------------------------------------------------------------------
    def step(self, feedback: ArrayLike | None, command: ArrayLike | None) -> FloatArray:
        """Consume ``p'_f[k]`` (N,) and ``v_c[k]`` (M,); return ``p'_c[k]`` (N,), finite and in limits.

        ``None`` or NaN entries mean absent. Raises ``ValueError`` only for a wrong shape or a
        non-numeric input, before any state changes.
        """
        params = self.params
        n, m = params.n_joints, params.n_controls
        q_f = _vector("feedback", feedback, n)
        v_c = _vector("command", command, m)

        finite_f = np.isfinite(q_f)
        plausible = finite_f & (q_f >= self._lower) & (q_f <= self._upper)
        rejected_f = finite_f & ~plausible
        q_f = np.where(plausible, q_f, np.nan)
        stuck = self._stuck(q_f)

        missing_c = np.isnan(v_c)
        valid_c = np.isfinite(v_c) & (np.abs(v_c) <= self.settings.max_command)
        rejected_c = ~missing_c & ~valid_c
        self._since_valid = np.where(valid_c, 0, self._since_valid + 1)
        timed_out = self._since_valid >= self._watchdog_steps
        entering = timed_out & ~self._timed_out
        self._timed_out = timed_out
        hold = bool(np.all(timed_out))

        used = np.where(valid_c, v_c, np.nan)
        used[timed_out] = 0.0
        window = np.concatenate([self._state.filter.commands[1:], used[None, :]])
        if np.any(entering):
            # Cancel the motion planned ahead of the hand: the d_c + 1 newest slots.
            future = window[-(params.d_c + 1) :]
            future[:, entering] = np.where(np.isnan(future[:, entering]), 0.0, future[:, entering])
        mask = self._alive & ~stuck & (not hold)

        estimator_fault = ""
        try:
            new_state, update = robust_step(params, self.settings.robust, self._state, q_f, window, mask)
            belief = new_state.filter.belief
            if not (np.all(np.isfinite(belief.x)) and np.all(np.isfinite(belief.P))):
                raise FloatingPointError("non-finite state")
            self._state = new_state
        except Exception as exc:  # never lose the state: keep the previous one, report why
            estimator_fault = f"{type(exc).__name__}: {exc}"
            update = UpdateDiagnostics(model_fault="estimator step failed")

        if hold and not self._holding and not estimator_fault:
            self._state = self._held_state(self._state, self._recent[0])
        self._holding = hold
        out = self._guarded_output(self._state.filter.belief.x)
        output_fault = out if isinstance(out, str) else ""
        if not isinstance(out, str):
            self._output, self._position = out
            self._recent.append(self._position.copy())

        diag = SafeDiagnostics(
            update=update,
            feedback_rejected=tuple(int(i) for i in np.flatnonzero(rejected_f)),
            stuck_joints=tuple(int(i) for i in np.flatnonzero(stuck)),
            dead_joints=self.dead_joints,
            commands_missing=tuple(int(i) for i in np.flatnonzero(missing_c)),
            commands_rejected=tuple(int(i) for i in np.flatnonzero(rejected_c)),
            watchdog=tuple(int(i) for i in np.flatnonzero(timed_out)),
            hold=hold,
            output_fault=output_fault,
            estimator_fault=estimator_fault,
        )
        self._count(diag, int(np.count_nonzero(entering)))
        return self._output.copy()

    def _held_state(self, state: RobustState, target: FloatArray) -> RobustState:
        """The state with the planned velocities (slots ``v[k] .. v[k+d_c]``) zero and the position
        moved so that Eq. 19's output is ``target`` (M,): where the hand is. Feedback and the zero
        commands then leave it there."""
        params = self.params
        m, d_f = params.n_controls, params.d_f
        x = state.filter.belief.x.copy()
        slots = x[m:].reshape(params.n_slots, m)
        slots[d_f:] = 0.0
        x[:m] = target - params.dt * slots[:d_f].sum(axis=0)
        belief = GaussianState(x, state.filter.belief.P)
        return state._replace(filter=SSHCState(belief, state.filter.commands, state.filter.monitor))

    def _stuck(self, q_f: FloatArray) -> np.ndarray:
        limit = self.settings.stuck_samples
        same = np.isfinite(q_f) & (q_f == self._last_reading)
        self._repeats = np.where(same, self._repeats + 1, 0)
        self._last_reading = q_f
        if limit is None:
            return np.zeros(q_f.shape[0], dtype=bool)
        return self._repeats >= limit - 1

    def _guarded_output(self, x: FloatArray) -> tuple[FloatArray, FloatArray] | str:
        """``(joint command, position)`` clipped to the limits, or why G could not give one."""
        params = self.params
        try:
            position = output_position(params, x)
            q = np.asarray(joint_command(params, x), dtype=np.float64)
        except Exception as exc:  # G is user code
            return f"G raised {type(exc).__name__}"
        if q.shape != (params.n_joints,):
            return f"G returned shape {q.shape}, expected ({params.n_joints},)"
        if not (np.all(np.isfinite(q)) and np.all(np.isfinite(position))):
            return "G returned non-finite values"
        return self.synergy.joint_limits.clip(q), position

    def _count(self, diag: SafeDiagnostics, trips: int) -> None:
        c, u = self._counts, diag.update
        increments: dict[str, Any] = {
            "steps": 1,
            "feedback_missing": len(u.missing_feedback),
            "feedback_rejected": len(diag.feedback_rejected),
            "stuck_samples": len(diag.stuck_joints),
            "joints_gated": len(u.gated_joints),
            "joints_weighted": len(u.weighted_joints),
            "joints_readmitted": len(u.readmitted_joints),
            "blocks_gated": int(u.block_gated),
            "nis_over_threshold": int(u.nis > u.nis_threshold),
            "commands_missing": len(diag.commands_missing),
            "commands_rejected": len(diag.commands_rejected),
            "watchdog_steps": int(bool(diag.watchdog)),
            "watchdog_trips": trips,
            "hold_steps": int(diag.hold),
            "output_faults": int(bool(diag.output_fault)),
            "estimator_faults": int(bool(diag.estimator_fault)),
            "model_faults": int(bool(u.model_fault)),
            "jitter_events": int(u.jitter != 0.0),
            "updates_skipped": int(u.update_skipped),
            "covariance_repairs": int(u.covariance_repaired),
        }
        for key, value in increments.items():
            c[key] += int(value)
        if np.isfinite(u.nis):
            self._nis_sum += u.nis
            self._nis_n += 1
        self._last = diag
