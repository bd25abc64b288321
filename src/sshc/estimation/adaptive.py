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

import numpy as np
from scipy.linalg import cho_solve
from scipy.stats import chi2

from sshc._validate import FloatArray, as_positive

__all__ = [
    "AdaptiveProcessNoise",
    "manifold_step",
    "manifold_step_from_information",
    "next_monitor",
    "noise_scale",
]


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

    def __post_init__(self) -> None:
        as_positive("time_constant", self.time_constant)
        if not 0.0 < self.false_alarm < 1.0:
            raise ValueError(f"false_alarm: must lie in (0, 1), got {self.false_alarm!r}")
        as_positive("gain", self.gain)
        if not np.isfinite(self.max_scale) or self.max_scale < 1.0:
            raise ValueError(f"max_scale: must be finite and >= 1, got {self.max_scale!r}")

    def beta(self, dt: float) -> float:
        """Weight of the newest sample in the moving average."""
        return 1.0 - float(np.exp(-dt / self.time_constant))

    def threshold(self, n_controls: int) -> float:
        """The chi-square quantile with M degrees of freedom for :attr:`false_alarm`."""
        return float(chi2.ppf(1.0 - self.false_alarm, n_controls))


def _information(jac: FloatArray, r_f_cho: tuple[FloatArray, bool]) -> tuple[FloatArray, FloatArray]:
    r_inv_j = cho_solve(r_f_cho, jac, check_finite=False)  # R_f^-1 J, (N, M)
    return r_inv_j, jac.T @ r_inv_j  # and J^T R_f^-1 J, (M, M)


def manifold_step(
    jac: FloatArray, feedback_innovation: FloatArray, r_f_cho: tuple[FloatArray, bool]
) -> FloatArray:
    """``delta = (J^T R_f^-1 J)^-1 J^T R_f^-1 e``: the innovation seen in control space, (M,).

    Where ``J`` has lost rank (a joint-limited map whose joints sit at their limits has zero
    Jacobian rows, and a control direction can then move no joint at all) ``J^T R_f^-1 J`` is
    singular and ``delta`` is the minimum-norm least-squares step: no part of the innovation is
    attributed to a direction the feedback cannot see.
    """
    r_inv_j, info = _information(jac, r_f_cho)
    return manifold_step_from_information(info, r_inv_j.T @ feedback_innovation)


def manifold_step_from_information(info: FloatArray, rhs: FloatArray) -> FloatArray:
    """``info^-1 rhs`` for ``info = J^T R_f^-1 J`` (M, M) and ``rhs = J^T R_f^-1 e`` (M,); the
    minimum-norm least-squares solution where ``info`` is singular."""
    try:
        return np.linalg.solve(info, rhs)
    except np.linalg.LinAlgError:
        step, *_ = np.linalg.lstsq(info, rhs, rcond=None)
        return np.asarray(step, dtype=np.float64)


def next_monitor(
    settings: AdaptiveProcessNoise,
    dt: float,
    monitor: FloatArray,
    jac: FloatArray,
    feedback_innovation: FloatArray,
    r_f_cho: tuple[FloatArray, bool],
) -> FloatArray:
    """The moving average ``a_k`` (M,) after this step's feedback innovation."""
    beta = settings.beta(dt)
    return (1.0 - beta) * monitor + beta * manifold_step(jac, feedback_innovation, r_f_cho)


def noise_scale(
    settings: AdaptiveProcessNoise,
    dt: float,
    monitor: FloatArray,
    jac: FloatArray,
    r_f_cho: tuple[FloatArray, bool],
) -> float:
    """``s_k`` >= 1, the factor on ``Q_p`` for the next prediction."""
    beta = settings.beta(dt)
    _, info = _information(jac, r_f_cho)
    d2 = (2.0 - beta) / beta * float(monitor @ info @ monitor)
    excess = d2 / settings.threshold(jac.shape[1]) - 1.0
    return float(min(settings.max_scale, 1.0 + settings.gain * max(0.0, excess)))
