"""Innovation-driven position process noise: the time-varying ``Q_k`` of Eq. 6.

Under feedback noise a fixed ``Q_p`` forces one compromise between compliance (how soon the hand
yields to a push along the manifold, how soon the estimate stops at an object the user keeps
closing on) and drift (how far noise alone walks the hand). Noise and a push differ in one way
the filter can see: noise gives innovations that average out, a push or a blocked finger gives
innovations that persist. This module watches the innovation of the feedback block, projected
onto the manifold, through an exponential moving average, and scales ``Q_p`` up while that
average is larger than noise explains.

With ``p`` the control-space position, ``J = dG/dp`` and ``R_f`` the feedback covariance, the
manifold projection of the feedback innovation ``e`` (N,) is the weighted least-squares step

    delta_k = (J^T R_f^-1 J)^-1 J^T R_f^-1 e_k                    (M,)

Its moving average ``a_k = (1 - beta) a_{k-1} + beta delta_k`` (``beta = 1 - exp(-dt / tau)``)
has, for white innovations of covariance ``R_f``, covariance ``beta / (2 - beta) (J^T R_f^-1 J)^-1``,
so ``d2_k = (2 - beta) / beta * a_k^T (J^T R_f^-1 J) a_k`` is about chi-square with M degrees of
freedom. The next step uses ``Q_p,k = s_k Q_p`` with
``s_k = min(max_scale, 1 + gain * max(0, d2_k / threshold - 1))`` and ``threshold`` the chi-square
quantile for the chosen false-alarm probability.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from sshc._validate import FloatArray, as_positive
from sshc.estimation.plan import FilterPlan
from sshc.features.base import Step
from sshc.features.gating import chi2_quantile

__all__ = ["AdaptiveProcessNoise", "AdaptiveState", "manifold_steps"]


@dataclass(frozen=True)
class AdaptiveProcessNoise:
    """Settings of the innovation-driven ``Q_p`` scaling.

    Parameters
    ----------
    time_constant : float
        ``tau``, seconds, of the innovation's moving average.
    false_alarm : float
        Probability that noise alone exceeds the threshold at a given step (sets the
        chi-square threshold).
    gain : float
        How fast ``s_k`` grows once the statistic is past its threshold.
    max_scale : float
        Upper bound of ``s_k``.
    """

    time_constant: float = 0.4
    false_alarm: float = 0.1
    gain: float = 300.0
    max_scale: float = 1e3
    name = "adaptive_noise"

    def __post_init__(self) -> None:
        as_positive("time_constant", self.time_constant)
        if isinstance(self.false_alarm, (bool, str)) or not 0.0 < self.false_alarm < 1.0:
            raise ValueError(f"false_alarm: must lie in (0, 1), got {self.false_alarm!r}")
        as_positive("gain", self.gain)
        if isinstance(self.max_scale, (bool, str)) or not np.isfinite(self.max_scale) or self.max_scale < 1.0:
            raise ValueError(f"max_scale: must be finite and >= 1, got {self.max_scale!r}")

    def beta(self, dt: float) -> float:
        """Weight of the newest sample in the moving average."""
        return 1.0 - float(np.exp(-dt / self.time_constant))

    def threshold(self, n_controls: int) -> float:
        """The chi-square quantile with M degrees of freedom for :attr:`false_alarm`."""
        return chi2_quantile(1.0 - self.false_alarm, n_controls)

    def start(self, plan: FilterPlan, positions: FloatArray) -> AdaptiveState:
        """Monitors at zero; each parameter set's ``R_f^-1``."""
        eye = np.eye(plan.n_joints)
        r_f_inv = np.stack([np.linalg.solve(r, eye) for r in plan.r_f])
        return AdaptiveState(np.zeros(positions.shape), r_f_inv)

    def noise(self, state: AdaptiveState, step: Step) -> FloatArray:
        """``s_k`` (B,) >= 1 from each monitor and ``dG/dp`` at the estimate before the prediction."""
        plan = step.plan
        beta = self.beta(plan.dt)
        jac = _jacobians(plan, step.state.x[:, : plan.n_controls])
        info = _information(state, step, jac)[1]
        d2 = (2.0 - beta) / beta * np.einsum("bi,bij,bj->b", state.monitor, info, state.monitor)
        excess = d2 / self.threshold(plan.n_controls) - 1.0
        return np.minimum(self.max_scale, 1.0 + self.gain * np.maximum(0.0, excess))

    def after(self, state: AdaptiveState, step: Step) -> AdaptiveState:
        """Move the monitors on by this step's feedback innovation (at the prediction, used rows)."""
        plan, predicted = step.plan, step.predicted
        assert predicted is not None
        m = plan.n_controls
        p_prior = predicted.prior.x[:, :m]
        if predicted.linearisation is None:
            assert plan.affine is not None
            value: FloatArray = p_prior @ plan.affine[1].T + plan.affine[0]
            jac: FloatArray = np.broadcast_to(plan.affine[1], (p_prior.shape[0], *plan.affine[1].shape))
        else:
            value, jac = predicted.linearisation.value, predicted.linearisation.jacobian
        used = step.feedback_used if step.feedback_used is not None else step.usable_feedback()
        innovation = np.where(used, step.feedback - value, 0.0)
        steps = manifold_steps(*_information(state, step, jac), innovation)
        beta = self.beta(plan.dt)
        return state._replace(monitor=(1.0 - beta) * state.monitor + beta * steps)


class AdaptiveState(NamedTuple):
    """The moving averages ``a_k`` (B, M) and each parameter set's ``R_f^-1`` (K, N, N)."""

    monitor: FloatArray
    r_f_inv: FloatArray


def _jacobians(plan: FilterPlan, p: FloatArray) -> FloatArray:
    if plan.affine is not None:
        return np.broadcast_to(plan.affine[1], (p.shape[0], *plan.affine[1].shape))
    return np.asarray(plan.synergy.jacobian_batch(p), dtype=np.float64)


def _information(state: AdaptiveState, step: Step, jac: FloatArray) -> tuple[FloatArray, FloatArray]:
    """``R_f^-1 J`` (B, N, M) and ``J^T R_f^-1 J`` (B, M, M) of each member."""
    r_f_inv = state.r_f_inv[step.state.group_param[step.state.group]]
    r_inv_j = r_f_inv @ jac
    return r_inv_j, np.swapaxes(jac, 1, 2) @ r_inv_j


def manifold_steps(r_inv_j: FloatArray, info: FloatArray, innovation: FloatArray) -> FloatArray:
    """``(J^T R^-1 J)^-1 J^T R^-1 e`` (B, M): the innovations ``e`` (B, N) seen in control space.

    Where ``J`` has lost rank (joints at their limits), the minimum-norm least-squares step: no
    part of the innovation is attributed to a direction the feedback cannot see.
    """
    rhs = np.einsum("bnm,bn->bm", r_inv_j, innovation)
    try:
        return np.linalg.solve(info, rhs[:, :, None])[:, :, 0]
    except np.linalg.LinAlgError:
        return np.stack([np.linalg.lstsq(i, r, rcond=None)[0] for i, r in zip(info, rhs, strict=True)])
