"""The SSHC's noise as a log-likelihood surface: the template scaled by four factors.

A point is the logarithms of four factors on a template's matrices (``Q_p, Q_v, R_f, R_c``, in
the order of :data:`NOISE_NAMES`); its value is the innovation log-likelihood of the filter alone
over recorded sessions (:mod:`sshc.diagnostics.innovations`, or the exact affine likelihood of
:mod:`sshc.diagnostics.likelihood` where it applies). :mod:`sshc.diagnostics.fitting` maximises it.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import numpy as np

from sshc._validate import FloatArray
from sshc.diagnostics.innovations import _as_batch, filter_innovations
from sshc.diagnostics.likelihood import affine_log_likelihood, supports_affine_likelihood
from sshc.estimation.model import SSHCParams
from sshc.estimation.plan import filter_plan

__all__ = ["NOISE_NAMES", "SeparateLikelihood", "noise_log_likelihood", "scaled_noise"]

#: The fitted noise matrices, in the order of the log-factors.
NOISE_NAMES: tuple[str, ...] = ("q_p", "q_v", "r_f", "r_c")


def scaled_noise(template: SSHCParams, log_scale: Sequence[float] | FloatArray) -> SSHCParams:
    """``template`` with ``Q_p, Q_v, R_f, R_c`` multiplied by ``exp(log_scale)`` (4,)."""
    factors = np.exp(np.asarray(log_scale, dtype=np.float64))
    if factors.shape != (4,):
        raise ValueError(f"log_scale: expected 4 values for {NOISE_NAMES}, got shape {factors.shape}")
    return dataclasses.replace(
        template,
        **{name: getattr(template, name) * float(f) for name, f in zip(NOISE_NAMES, factors, strict=True)},
    )


def noise_log_likelihood(
    template: SSHCParams,
    log_scales: FloatArray,
    feedback: FloatArray,
    commands: FloatArray,
    *,
    initial_position: FloatArray | None = None,
    initial_variance: float = 1e-4,
    commands_once: bool = True,
    aligned: bool = False,
) -> FloatArray:
    """The innovation log-likelihood of each session at each of K points, shape (K, S).

    ``log_scales`` ``(K, 4)``; ``feedback`` ``(T, N)`` or ``(T, S, N)``, ``commands`` likewise;
    the filter starts at rest at ``initial_position`` with ``initial_variance`` times I.
    The exact likelihood of an affine map without the box on complete data is computed by
    :func:`~sshc.diagnostics.likelihood.affine_log_likelihood` (the same numbers to rounding).
    """
    points = np.atleast_2d(np.asarray(log_scales, dtype=np.float64))
    sets = [scaled_noise(template, row) for row in points]
    if commands_once and not aligned:
        plan = filter_plan(sets)
        fb = _as_batch("feedback", feedback, plan.n_joints)
        cmd = _as_batch("commands", commands, plan.n_controls)
        if fb.shape[:2] == cmd.shape[:2] and supports_affine_likelihood(plan, fb, cmd):
            n_sessions, m = fb.shape[1], plan.n_controls
            if initial_position is None:
                start = np.tile(plan.control_box.clip(np.zeros(m)), (n_sessions, 1))
            else:
                start = np.broadcast_to(np.asarray(initial_position, dtype=np.float64), (n_sessions, m))
            return affine_log_likelihood(sets, fb, cmd, start, initial_variance=initial_variance)
    record = filter_innovations(
        sets,
        feedback,
        commands,
        initial_position=initial_position,
        initial_variance=initial_variance,
        commands_once=commands_once,
        aligned=aligned,
        keep_standardised=False,
    )
    return record.log_likelihood.reshape(len(sets), -1)


class SeparateLikelihood:
    """Each session's log-likelihood at its own K points: ``(S, K, 4)`` log-factors to ``(K, S)``."""

    def __init__(
        self,
        template: SSHCParams,
        feedback: FloatArray,
        commands: FloatArray,
        initial_position: FloatArray | None,
        *,
        initial_variance: float,
        commands_once: bool,
        aligned: bool,
    ) -> None:
        plan = filter_plan(template)
        self.template = template
        self.feedback = _as_batch("feedback", feedback, plan.n_joints)
        self.commands = _as_batch("commands", commands, plan.n_controls)
        if self.feedback.shape[:2] != self.commands.shape[:2]:
            raise ValueError(
                f"commands: {self.commands.shape[:2]} steps and sessions, feedback has "
                f"{self.feedback.shape[:2]}"
            )
        n_sessions, m = self.feedback.shape[1], plan.n_controls
        if initial_position is None:
            self.start = np.tile(plan.control_box.clip(np.zeros(m)), (n_sessions, 1))
        else:
            self.start = np.array(np.broadcast_to(np.asarray(initial_position, float), (n_sessions, m)))
        self.fast = (
            commands_once and not aligned and supports_affine_likelihood(plan, self.feedback, self.commands)
        )
        self.commands_once, self.aligned = commands_once, aligned
        self.initial_variance = initial_variance

    def __call__(self, points: FloatArray) -> FloatArray:
        n_sessions, k_points = points.shape[:2]
        if self.fast:
            sets = [scaled_noise(self.template, row) for row in points.reshape(-1, 4)]
            index = np.repeat(np.arange(n_sessions), k_points)
            values = affine_log_likelihood(
                sets,
                self.feedback,
                self.commands,
                self.start,
                initial_variance=self.initial_variance,
                sessions=index,
            )
            return values.reshape(n_sessions, k_points).T
        return np.stack(
            [
                noise_log_likelihood(
                    self.template,
                    points[s],
                    self.feedback[:, s],
                    self.commands[:, s],
                    initial_position=self.start[s],
                    initial_variance=self.initial_variance,
                    commands_once=self.commands_once,
                    aligned=self.aligned,
                )[:, 0]
                for s in range(n_sessions)
            ],
            axis=1,
        )
