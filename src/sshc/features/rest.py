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
- the only thing that moves a resting estimate is the model's own push test
  (:mod:`sshc.features.rest_cusum`, ``push_test``): CUSUMs of the feedback projected onto the
  manifold, along the directions a push of one joint moves it, with the noise ``R_f`` the filter
  assumes, each tuned to the signal-to-noise ratio a push of ``push_size`` joint units of its
  joint shows, at most ``size`` (or all to ``size``); where one fires, the estimate restarts at the
  mean of the feedback since the push began and keeps absorbing the samples that follow.
  Compliance comes from the evidence of a persistent displacement, not from a gain that also
  follows noise.

The covariance is left as the filter makes it, so when the user commands again the filter is in
its usual steady state. With a command, or during the first ``settle`` samples of zero command,
nothing changes: the step is the filter's (and the other features') bit for bit. Pure functions,
batch-first (``B`` members).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from sshc._validate import BoolArray, FloatArray
from sshc.estimation.plan import FilterPlan
from sshc.features.base import Step, clip
from sshc.features.rest_cusum import CusumTracks, cusum_start, cusum_step, push_geometry
from sshc.features.rest_noise import RestNoise, noise_scale, noise_start, noise_step, rescaled
from sshc.features.rest_one import one_after, one_restart
from sshc.features.rest_state import OneRest, RestState, as_rest_state, one_rest

__all__ = ["RestHold", "RestState", "held_state", "resting"]

IntArray = NDArray[np.int64]


@dataclass(frozen=True)
class RestHold:
    """Settings of the rest model.

    Parameters
    ----------
    settle : int or None
        Samples of zero command before the estimate is held (at least the command window's
        ``d_f + d_c + 1`` samples and the servo's settling time); None: twice the command window
        (10 on the paper's hand).
    push_test : bool
        Whether the push test runs (False: the resting estimate never moves).
    threshold : float
        CUSUM log-likelihood ratio above which the hand counts as moved, nats (11.75: on the
        paper's hand at its noise, about as many false restarts as the single size at 12).
    size : float
        With ``per_direction``: the largest per-sample signal-to-noise ratio a CUSUM is tuned to
        (a CUSUM tuned to more is a test of a few samples, whose false alarms follow the noise's
        tails rather than the threshold; at low noise every direction takes it). Without: the
        push every CUSUM is tuned to, as its per-sample signal-to-noise ratio along its direction,
        whatever the joint (0.55 with ``threshold`` 12 is the former rest model: the paper's 0.3
        push of the middle finger at its noise sd 0.548).
    per_direction : bool
        Whether each direction's CUSUM is tuned to its own joint's push of ``push_size``.
    push_size : float
        With ``per_direction``, the push the CUSUMs are tuned to, in joint units: each direction's
        CUSUM takes the per-sample signal-to-noise ratio a push of this size of its joint shows on
        the manifold (``push_size`` times the direction's Mahalanobis length per joint unit,
        :func:`~sshc.features.rest_cusum.push_geometry`, with the ``R_f`` the filter assumes),
        at most ``size``; on the paper's hand at its noise 0.3 gives 0.548 for the middle finger,
        0.387 for the index and the thumb.
    noise_ratio : float
        How far, as a ratio of standard deviations, the feedback noise measured over the rest may
        be from ``R_f`` before the push test weighs the feedback with the measured noise instead
        (:mod:`sshc.features.rest_noise`; ``inf``: always ``R_f``). Noise-free feedback is then
        tested as noise-free: a displacement of over half ``push_size`` is found at once.
    noise_samples : int
        Second differences of the rest's feedback before the measured noise can be used.
    noise_window : int
        Second differences the noise is measured over: the first of the rest (the noise does not
        change while the hand rests, and a long rest then costs nothing more).
    """

    settle: int | None = None
    push_test: bool = True
    threshold: float = 11.75
    size: float = 0.55
    per_direction: bool = True
    push_size: float = 0.3
    noise_ratio: float = 2.0
    noise_samples: int = 50
    noise_window: int = 500
    name = "rest_hold"

    def __post_init__(self) -> None:
        value = self.settle
        if value is not None and (isinstance(value, bool) or not isinstance(value, int) or value < 1):
            raise ValueError(f"settle: must be an integer >= 1 or None, got {value!r}")
        for name, least in (("noise_samples", 1), ("noise_window", self.noise_samples)):
            count = getattr(self, name)
            if isinstance(count, bool) or not isinstance(count, int) or count < least:
                raise ValueError(f"{name}: must be an integer >= {least}, got {count!r}")
        ratio = self.noise_ratio
        if isinstance(ratio, bool) or not isinstance(ratio, (int, float, np.floating)):
            raise ValueError(f"noise_ratio: expected a real number, got {ratio!r}")
        if not ratio > 1.0:  # NaN fails too
            raise ValueError(f"noise_ratio: must be > 1 (inf: always R_f), got {ratio!r}")
        if not isinstance(self.push_test, bool):
            raise ValueError(f"push_test: must be True or False, got {self.push_test!r}")
        if not isinstance(self.per_direction, bool):
            raise ValueError(f"per_direction: must be True or False, got {self.per_direction!r}")
        for name in ("threshold", "size", "push_size"):
            number = getattr(self, name)
            if isinstance(number, bool) or not isinstance(number, (int, float, np.floating)):
                raise ValueError(f"{name}: expected a real number, got {number!r}")
            if not (np.isfinite(number) and number > 0.0):
                raise ValueError(f"{name}: must be a finite number > 0, got {number!r}")

    def settle_for(self, plan: FilterPlan) -> int:
        """``settle``, or twice the command window of ``plan`` where it is None."""
        return 2 * plan.n_slots if self.settle is None else self.settle

    def start(self, plan: FilterPlan, positions: FloatArray) -> RestState | OneRest:
        """No rest yet (a controller starts as if the user had just stopped commanding); one
        member: its :class:`~sshc.features.rest_state.OneRest`."""
        if self.settle is not None and self.settle < plan.n_slots:
            raise ValueError(
                f"rest_hold.settle: must be at least the command window's {plan.n_slots} samples, "
                f"got {self.settle}"
            )
        size = positions.shape[0]
        zeros = np.zeros(size, dtype=np.int64)
        k = plan.n_joints
        state = RestState(
            rest=zeros,
            held=zeros.copy(),
            reference=np.zeros((size, plan.n_controls)),
            directions=np.zeros((size, k, plan.n_controls)),
            gain=np.zeros((size, plan.n_controls, plan.n_joints)),
            sizes=np.zeros((size, k)),
            tracks=cusum_start(size, k, plan.n_controls),
            restarts=zeros.copy(),
            noise=noise_start(size, plan.n_joints),
        )
        if size > 1:
            return state
        box, limits = plan.control_box, plan.synergy.joint_limits
        bounds = (box.lower.tolist(), box.upper.tolist(), limits.lower.tolist(), limits.upper.tolist())
        return one_rest(state, bounds)

    def restart(self, state: RestState | OneRest, step: Step) -> RestState | OneRest:
        """Count the rest; test the held members' feedback and restart where the hand was moved."""
        if isinstance(state, OneRest):  # one member (start's form for B = 1)
            return one_restart(self, state, step)
        settle = self.settle_for(step.plan)
        rest, holding = resting(state.rest, step.command, settle)
        state = state._replace(rest=rest)
        if not self.push_test or not holding.any():
            return state
        plan, m = step.plan, step.plan.n_controls
        x = step.state.x
        starting = holding & (rest == settle + 1)
        reference, directions, gain, tracks = state.reference, state.directions, state.gain, state.tracks
        sizes, noise = state.sizes, state.noise
        if starting.any():
            # The rest begins: the reference is the estimate the hold keeps, the CUSUMs start at 0.
            reference = np.where(starting[:, None], x[:, :m], reference)
            rows = np.flatnonzero(starting)
            jac = np.asarray(plan.synergy.jacobian_batch(x[rows, :m]), dtype=np.float64)
            params = step.state.group_param[step.state.group]
            r_f = plan.r_f[np.zeros(rows.size, dtype=np.int64) if plan.size == 1 else params[rows]]
            directions, gain, sizes = directions.copy(), gain.copy(), sizes.copy()
            directions[rows], gain[rows], length = push_geometry(jac, r_f)
            if self.per_direction:
                sizes[rows] = np.minimum(float(self.push_size) * length, float(self.size))
            fresh = cusum_start(rows.size, directions.shape[1], m)
            tracks = CusumTracks(*(_put(old, new, rows) for old, new in zip(tracks, fresh, strict=True)))
            quiet = noise_start(rows.size, plan.n_joints, r_f)
            noise = RestNoise(*(_put(old, new, rows) for old, new in zip(noise, quiet, strict=True)))
        testing = holding
        if not (step.feedback_finite and step.feedback_valid is None):
            # A member with a reading missing or rejected waits (its positions would be noisier).
            testing = holding & step.usable_feedback().all(axis=1)
        if testing.any():
            z = step.evidence().positions
            limits = plan.synergy.joint_limits
            posture = clip(limits, np.asarray(plan.synergy.evaluate_batch(reference), dtype=np.float64))
            residual = np.where(testing[:, None], step.feedback - posture, 0.0)
            innovation = np.einsum("bmn,bn->bm", gain, residual)
            size: float | FloatArray = sizes if self.per_direction else float(self.size)
            if np.isfinite(self.noise_ratio):
                noise = noise_step(noise, step.feedback, testing & (noise.differences < self.noise_window))
                scale, used = noise_scale(noise, self.noise_ratio, self.noise_samples)
                if used.any():
                    k = directions.shape[1]
                    innovation, size = rescaled(innovation, size, scale, used, k, float(self.size))
            tracks, reference, fired, moved = cusum_step(
                tracks, directions, innovation, z, reference, size, self.threshold, testing
            )
            if moved.any():
                reference = np.where(moved[:, None], clip(plan.control_box, reference), reference)
                x = x.copy()
                x[moved, :m] = reference[moved]
                step.state = step.state._replace(x=x)
            if fired.any():
                step.diagnostics["push_restarts"] = fired
                state = state._replace(restarts=state.restarts + fired)
        return state._replace(
            reference=reference, directions=directions, gain=gain, sizes=sizes, tracks=tracks, noise=noise
        )

    def after(self, state: RestState | OneRest, step: Step) -> RestState | OneRest:
        """Set the estimate of each resting member back to where it was when the step began."""
        if isinstance(state, OneRest):
            return one_after(self, state, step)
        holding = state.rest > self.settle_for(step.plan)
        if not holding.any():
            return state
        assert step.start_positions is not None
        x = held_state(step.plan, step.state.x, step.start_positions, holding)
        step.state = step.state._replace(x=x)
        step.diagnostics["rest_hold"] = holding
        return state._replace(held=state.held + holding)

    def settled(self, state: RestState | OneRest) -> RestState:
        """The state as :class:`RestState` (one member's, converted: the same values)."""
        return as_rest_state(state) if isinstance(state, OneRest) else state

    def summary(self, state: RestState | OneRest) -> dict[str, float]:
        """``rest_held_steps``: member-steps whose estimate the rest model held, summed; with the
        push test, ``push_restarts``: how many times it restarted an estimate."""
        out = {"rest_held_steps": float(np.sum(state.held))}
        if self.push_test:
            out["push_restarts"] = float(np.sum(state.restarts))
        return out


def _put(old: FloatArray, new: FloatArray, rows: IntArray) -> FloatArray:
    out = old.copy()
    out[rows] = new
    return out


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
