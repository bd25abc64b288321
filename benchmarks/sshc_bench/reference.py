"""filterpy's ExtendedKalmanFilter on the SSHC's model, and the agreement check before timing.

The filterpy filter is built on the identical model: the SSHC's ``F``, ``Q``, ``R``, the
measurement ``h(x) = [G(p), velocity slots]`` and its Jacobian ``H``. Around it sits the SSHC's
input and output, as a user of filterpy would have to write them: the command window shifted and
stacked into the measurement (Eq. 9), the position projected onto the control box after the update
when the parameters ask for it (``constrain_to_box``, as the SSHC does), and the joint command of
Eq. 18-19. Timing it times all of that.

:func:`max_disagreement` runs the filter alone (:func:`sshc_bench.models.make_controller`), the
dense reference (:func:`sshc.estimation.ekf.sshc_step`) and filterpy side by side on the same
inputs and returns the largest difference of their means, covariances and joint commands;
:func:`check_agreement` raises when it exceeds :data:`AGREEMENT_TOL`.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from sshc._validate import FloatArray
from sshc.estimation.ekf import SSHCState, initial_state, joint_command, sshc_step
from sshc.estimation.model import SSHCParams
from sshc_bench.models import make_controller

__all__ = ["AGREEMENT_TOL", "FilterpyRunner", "check_agreement", "max_disagreement"]

#: Largest difference allowed between the implementations before anything is timed.
AGREEMENT_TOL = 1e-9


class FilterpyRunner:
    """One SSHC step on filterpy's ExtendedKalmanFilter (column vectors inside, 1-D outside).

    Parameters
    ----------
    params : SSHCParams
        The model (``F``, ``Q``, ``R``, ``G``).
    state : SSHCState
        The start: mean, covariance and command window.
    """

    def __init__(self, params: SSHCParams, state: SSHCState) -> None:
        from filterpy.kalman import ExtendedKalmanFilter  # the benchmark's optional dependency

        m, n = params.n_controls, params.n_joints
        self.params = params
        self.ekf = ExtendedKalmanFilter(dim_x=params.n_state, dim_z=params.n_measurement)
        self.ekf.F = np.array(params.F)
        self.ekf.Q = np.array(params.Q)
        self.ekf.R = np.array(params.R)
        self.ekf.x = state.belief.x[:, None].copy()
        self.ekf.P = state.belief.P.copy()
        self.commands = state.commands.copy()
        self._h = np.zeros((params.n_measurement, params.n_state))
        self._h[n:, m:] = np.eye(params.n_state - m)
        self._box = params.synergy.control_box

    @property
    def x(self) -> FloatArray:
        """The posterior mean ``(n,)``."""
        return np.asarray(self.ekf.x[:, 0])

    @property
    def P(self) -> FloatArray:
        """The posterior covariance ``(n, n)``."""
        return np.asarray(self.ekf.P)

    def _jacobian(self, x: FloatArray) -> FloatArray:
        m = self.params.n_controls
        h = self._h.copy()
        h[: self.params.n_joints, :m] = self.params.synergy.jacobian(x[:m, 0])
        return h

    def _hx(self, x: FloatArray) -> FloatArray:
        m = self.params.n_controls
        return np.concatenate([self.params.synergy(x[:m, 0]), x[m:, 0]])[:, None]

    def step(self, feedback: FloatArray, command: FloatArray) -> FloatArray:
        """Shift in ``command`` (M,), predict, update on ``feedback`` (N,); return ``p'_c`` (N,)."""
        self.commands = np.concatenate([self.commands[1:], command[None, :]])
        z = np.concatenate([feedback, self.commands.ravel()])[:, None]
        self.ekf.predict()
        self.ekf.update(z, self._jacobian, self._hx)
        if self.params.constrain_to_box:
            m = self.params.n_controls
            p = self.ekf.x[:m, 0]
            if not self._box.contains(p):
                self.ekf.x[:m, 0] = self._box.clip(p)
        return joint_command(self.params, self.ekf.x[:, 0])


def max_disagreement(
    params: SSHCParams,
    feedback: FloatArray,
    command: FloatArray,
    steps: int,
    *,
    filterpy_params: SSHCParams | None = None,
) -> dict[str, Any]:
    """The largest differences over ``steps`` steps of the filter alone, the dense reference and filterpy.

    Parameters
    ----------
    params : SSHCParams
    feedback, command : ndarray, shapes (T, N) and (T, M)
        The inputs, ``T >= steps``.
    steps : int
    filterpy_params : SSHCParams, optional
        The model filterpy is built on (default ``params``; another one shows that the check
        catches a different model).

    Returns
    -------
    dict
        ``{"filter_vs_dense": d1, "filterpy_vs_dense": d2, "max_abs_diff": max(d1, d2), "steps": steps}``:
        maxima over the steps of the absolute differences of means, covariances and joint commands.
    """
    start = params.synergy.control_box.clip(np.zeros(params.n_controls))
    controller = make_controller(params, default=False)
    controller.reset(start)
    variance = controller.initial_variance
    dense = initial_state(params, start, position_variance=variance, velocity_variance=variance)
    runner = FilterpyRunner(params if filterpy_params is None else filterpy_params, dense)
    ours_worst = fp_worst = 0.0
    for k in range(steps):
        out = controller.step(feedback[k], command[k])
        dense, out_dense = sshc_step(params, dense, feedback[k], command[k])
        out_fp = runner.step(feedback[k], command[k])
        state = controller.state
        ours = (state.x[0] - dense.belief.x, state.P[state.group[0]] - dense.belief.P, out - out_dense)
        theirs = (runner.x - dense.belief.x, runner.P - dense.belief.P, out_fp - out_dense)
        ours_worst = max(ours_worst, *(float(np.max(np.abs(d))) for d in ours))
        fp_worst = max(fp_worst, *(float(np.max(np.abs(d))) for d in theirs))
    return {
        "filter_vs_dense": ours_worst,
        "filterpy_vs_dense": fp_worst,
        "max_abs_diff": max(ours_worst, fp_worst),
        "steps": int(steps),
    }


def check_agreement(
    params: SSHCParams, feedback: FloatArray, command: FloatArray, steps: int
) -> dict[str, Any]:
    """:func:`max_disagreement`, raising ``RuntimeError`` above :data:`AGREEMENT_TOL`."""
    found = max_disagreement(params, feedback, command, steps)
    if not found["max_abs_diff"] <= AGREEMENT_TOL:
        raise RuntimeError(
            f"implementations disagree by {found['max_abs_diff']:.3e} > {AGREEMENT_TOL} "
            f"(filter alone vs dense {found['filter_vs_dense']:.3e}, "
            f"filterpy vs dense {found['filterpy_vs_dense']:.3e})"
        )
    return found
