"""The reference kernel: the textbook EKF of Eq. 10-16, member by member, with dense matrices.

``P = F P F^T + Q``; ``H = blockdiag(J, I)``; on the valid rows ``S = H P H^T + R``, the gain
``K = P H^T S^-1`` by a Cholesky solve, ``x+ = x + K (z - h)`` and the Joseph form
``P+ = (I - K H) P (I - K H)^T + K R K^T``, symmetrised. It supports everything and is fast at
nothing: it is the oracle every other kernel is checked against, and the filterpy comparison
checks it.
"""

from __future__ import annotations

import numpy as np
from scipy.linalg import cho_factor, cho_solve

from sshc._validate import FloatArray
from sshc.estimation.kernels.base import CAPABILITIES, Linearisation, Measurement, Posterior, Prior
from sshc.estimation.layout import FilterState
from sshc.estimation.plan import FilterPlan

__all__ = ["ReferenceKernel"]


class ReferenceKernel:
    """Dense Eq. 10-16 per member (see the module docstring)."""

    name = "reference"
    supports = CAPABILITIES

    def predict(self, plan: FilterPlan, state: FilterState, q_scale: FloatArray | None) -> Prior:
        f = plan.transition
        x = state.x @ f.T
        p = np.empty_like(state.P)
        m = plan.n_controls
        for g in range(state.P.shape[0]):
            k = int(state.group_param[g])
            pg = f @ state.P[g] @ f.T + plan.q[k]
            if q_scale is not None and q_scale[g] != 1.0:
                pg[:m, :m] += (q_scale[g] - 1.0) * plan.q_p[k]
            p[g] = 0.5 * (pg + pg.T)
        return Prior(x, p)

    def condition_on(
        self,
        plan: FilterPlan,
        state: FilterState,
        prior: Prior,
        measurement: Measurement,
        linearisation: Linearisation | None,
    ) -> Posterior:
        m, n_joints, n = plan.n_controls, plan.n_joints, plan.n_state
        b = prior.x.shape[0]
        x_post = np.empty_like(prior.x)
        p_post = np.empty_like(prior.P)
        nis = np.zeros(b)
        done = np.zeros(prior.P.shape[0], dtype=bool)
        for i in range(b):
            g = int(state.group[i])
            k = int(state.group_param[g])
            x = prior.x[i]
            if linearisation is None:
                assert plan.affine is not None
                origin, weights = plan.affine
                value, jac = origin + weights @ x[:m], weights
            else:
                value, jac = linearisation.value[i], linearisation.jacobian[i]
            big_h = np.zeros((plan.n_meas, n))
            big_h[:n_joints, :m] = jac
            big_h[n_joints:, m:] = np.eye(n - m)
            z = np.concatenate([measurement.feedback[i], measurement.window[i]])
            innovation = z - np.concatenate([value, x[m:]])
            r = plan.r[k].copy()
            if measurement.r_scale is not None:
                d = np.concatenate([measurement.r_scale[g], np.ones(plan.n_meas - n_joints)])
                r = r * d[:, None] * d[None, :]
            valid = np.ones(plan.n_meas, dtype=bool)
            if measurement.feedback_valid is not None:
                valid[:n_joints] = measurement.feedback_valid[g]
            if measurement.window_valid is not None:
                valid[n_joints:] = measurement.window_valid[g]
            rows = np.flatnonzero(valid)
            if rows.size == 0:
                x_post[i], p_post[g], done[g] = x, prior.P[g], True
                continue
            h_v, r_v, nu = big_h[rows], r[np.ix_(rows, rows)], innovation[rows]
            ph_t = prior.P[g] @ h_v.T
            s = h_v @ ph_t + r_v  # Eq. 13
            factor = cho_factor(s, lower=True, check_finite=False)
            gain = cho_solve(factor, ph_t.T, check_finite=False).T  # Eq. 14
            x_post[i] = x + gain @ nu  # Eq. 15
            feedback_rows = rows < n_joints
            if np.any(feedback_rows):
                s_f = s[np.ix_(feedback_rows, feedback_rows)]
                e_f = nu[feedback_rows]
                nis[i] = float(e_f @ np.linalg.solve(s_f, e_f))
            if not done[g]:
                i_kh = np.eye(n) - gain @ h_v
                pg = i_kh @ prior.P[g] @ i_kh.T + gain @ r_v @ gain.T  # Eq. 16, Joseph form
                p_post[g], done[g] = 0.5 * (pg + pg.T), True
        return Posterior(x_post, p_post, nis)
