"""Robust measurement update of the SSHC: missing data per component, innovation gating, safe factorisation.

Everything here is a pure function of immutable inputs; the stateful safety shell is
:class:`sshc.controllers.safe.SafeSSHController`.

Missing data
    A NaN in the feedback ``(N,)`` or in the command window ``(L, M)``, a joint left out by the
    caller's mask, or a row whose prediction ``h(x)`` is not finite, drops that row of ``H``, ``R``
    and the innovation for this step (:func:`masked_condition_on`). With no row left the step is a
    prediction only.

Gating (feedback block only; commands are screened by the controller)
    With ``e`` the feedback innovation and ``S_f = J P_pp J^T + R_f`` its covariance:

    * per joint, the leave-one-out residual ``r_i = (S_f^-1 e)_i / sqrt((S_f^-1)_ii)`` is the
      innovation of joint i standardised against what the *other* joints predict for it; one joint
      spiking while the others agree gives a large ``|r_i|`` on that joint only. The worst joint
      with ``|r_i| > joint_threshold`` is rejected and the test repeated on the rest (or, with
      ``huber=True``, every such joint keeps its row with ``R`` scaled by ``|r_i| / threshold``);
    * the block's NIS ``e^T S_f^-1 e`` over the remaining joints is compared with the chi-square
      quantile of probability ``1 - nis_false_alarm``; above it the whole block is dropped.

    The default ``joint_threshold = 4`` (standard deviations): under the model ``r_i ~ N(0, 1)``,
    so a joint is falsely rejected with probability 6.3e-5 per sample (about once in 100 s for
    three joints at 50 Hz), and a false rejection costs one sample of one joint. A +5 spike at the
    paper's feedback noise (sd 0.548) is 9 sd and is rejected with a wide margin. The NIS gate's
    ``nis_false_alarm = 1e-4`` matches that per-sample false-alarm scale for the block.

    A gate must not lock out a change in the world (a push, a contact, a model error): a joint
    (or the block) rejected ``readmit_after`` samples in a row is read again. A readmitted joint
    stays read while it settles: its failure count (capped at ``2 readmit_after``) drops by one per
    passed sample, and the joint can be gated again only once the count is below ``readmit_after``
    (the block: once it passes the test on its own). Without that hysteresis, one noisy pass would
    make a settled contact gateable again, and a 20-joint hand's stopped fingers were locked out
    in bursts of ``readmit_after`` samples while the command kept closing the hand.

Failed factorisation
    If ``S`` cannot be factorised (or the result is not finite), ``jitter * mean(diag S) * I`` is
    added for each level of ``settings.jitter`` in turn; if every level fails the update is
    skipped and ``P`` is inflated by ``1 + inflation`` (or rebuilt from ``Q`` if it is not
    finite). Each of these is recorded in :class:`UpdateDiagnostics`.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray
from scipy.stats import chi2

from sshc._validate import BoolArray, FloatArray, as_nonnegative_int, as_positive
from sshc.estimation.adaptive import next_monitor, noise_scale
from sshc.estimation.ekf import GaussianState, SSHCState, condition_on, measurement_model, predict
from sshc.estimation.gating import GateResult, gate_feedback
from sshc.estimation.masked import MaskedUpdate, factor_with_jitter, masked_condition_on
from sshc.estimation.model import SSHCParams

__all__ = [
    "GateResult",
    "MaskedUpdate",
    "RobustSettings",
    "RobustState",
    "UpdateDiagnostics",
    "factor_with_jitter",
    "gate_feedback",
    "masked_condition_on",
    "robust_initial_state",
    "robust_step",
]

IntArray = NDArray[np.int64]


@dataclass(frozen=True)
class RobustSettings:
    """Immutable settings of the robust update (see the module docstring for the rationale).

    Parameters
    ----------
    joint_threshold : float
        Per-joint gate on the leave-one-out standardised residual, in standard deviations.
    nis_false_alarm : float
        False-alarm probability of the block NIS chi-square gate, in (0, 1).
    huber : bool
        Down-weight outlying joints (``R_ii`` scaled by ``|r_i| / joint_threshold``) instead of
        rejecting them.
    readmit_after : int
        Consecutive rejections after which a joint or the block is read again (>= 1).
    jitter : tuple of float
        Relative diagonal loads tried, in order, when ``S`` fails to factorise.
    inflation : float
        ``P`` grows by the factor ``1 + inflation`` when an update has to be skipped.
    """

    joint_threshold: float = 4.0
    nis_false_alarm: float = 1e-4
    huber: bool = False
    readmit_after: int = 25
    jitter: tuple[float, ...] = (1e-10, 1e-8, 1e-6)
    inflation: float = 0.05

    def __post_init__(self) -> None:
        as_positive("joint_threshold", self.joint_threshold)
        if not 0.0 < self.nis_false_alarm < 1.0:
            raise ValueError(f"nis_false_alarm: must lie in (0, 1), got {self.nis_false_alarm!r}")
        if not isinstance(self.huber, bool):
            raise ValueError(f"huber: must be True or False, got {self.huber!r}")
        if as_nonnegative_int("readmit_after", self.readmit_after) < 1:
            raise ValueError("readmit_after: must be >= 1")
        jitter = tuple(float(j) for j in self.jitter)
        for level in jitter:
            as_positive("jitter", level)
        object.__setattr__(self, "jitter", jitter)
        as_positive("inflation", self.inflation)

    def nis_threshold(self, dof: int) -> float:
        """The chi-square quantile with ``dof`` degrees of freedom for :attr:`nis_false_alarm`."""
        return _chi2_quantile(1.0 - self.nis_false_alarm, dof)


@lru_cache(maxsize=256)
def _chi2_quantile(probability: float, dof: int) -> float:
    return float(chi2.ppf(probability, dof))


class RobustState(NamedTuple):
    """The filter state plus the gate's memory.

    Attributes
    ----------
    filter : SSHCState
        Belief and command window (NaN entries of the window are missing commands).
    joint_run : ndarray of int64, shape (N,)
        Consecutive samples each joint has failed the gate.
    block_run : int
        Consecutive samples the feedback block has failed the NIS gate.
    """

    filter: SSHCState
    joint_run: IntArray
    block_run: int = 0


class UpdateDiagnostics(NamedTuple):
    """What one robust step did. Joint indices are tuples, counts ints, ``nis`` NaN if unused.

    Attributes
    ----------
    nis, nis_dof, nis_threshold : float, int, float
        Feedback-block NIS over the joints left after per-joint gating, its degrees of freedom
        and the gate's threshold.
    block_gated : bool
        The whole feedback block was dropped by the NIS gate.
    gated_joints, weighted_joints, readmitted_joints : tuple of int
        Joints rejected by the per-joint gate, down-weighted (Huber), read despite failing.
    missing_feedback : tuple of int
        Joints without a usable reading (NaN, masked by the caller, or ``G`` not finite there).
    missing_commands : int
        Command-window entries (components) that were missing.
    jitter : float
        Relative diagonal load that made ``S`` factorisable (0 if none was needed, NaN if none did).
    update_skipped, covariance_repaired : bool
        The update was skipped (``P`` inflated); ``P`` had to be rebuilt.
    model_fault : str
        Empty, or why the measurement model could not be used for the feedback block.
    """

    nis: float = float("nan")
    nis_dof: int = 0
    nis_threshold: float = float("nan")
    block_gated: bool = False
    gated_joints: tuple[int, ...] = ()
    weighted_joints: tuple[int, ...] = ()
    readmitted_joints: tuple[int, ...] = ()
    missing_feedback: tuple[int, ...] = ()
    missing_commands: int = 0
    jitter: float = 0.0
    update_skipped: bool = False
    covariance_repaired: bool = False
    model_fault: str = ""


def robust_initial_state(params: SSHCParams, filter_state: SSHCState) -> RobustState:
    """Wrap an :class:`SSHCState` (e.g. from :func:`~sshc.estimation.ekf.initial_state`)."""
    return RobustState(filter_state, np.zeros(params.n_joints, dtype=np.int64), 0)


def _model(params: SSHCParams, x: FloatArray) -> tuple[FloatArray, FloatArray, str]:
    """``h(x)`` and ``H`` as :func:`measurement_model`; if G fails, NaN feedback rows and a reason."""
    n_joints, m = params.n_joints, params.n_controls
    try:
        h, big_h = measurement_model(params, x)
        fault = (
            "" if h.shape == (params.n_measurement,) else f"G returned {h.shape[0] - x[m:].shape[0]} values"
        )
    except Exception as exc:  # G is user code: any failure means "feedback block unusable"
        fault = f"G raised {type(exc).__name__}"
    if fault:
        h = np.concatenate([np.full(n_joints, np.nan), x[m:]])
        big_h = np.zeros((params.n_measurement, params.n_state))
        big_h[n_joints:, m:] = np.eye(params.n_state - m)
        return h, big_h, fault
    if not np.all(np.isfinite(big_h[:n_joints, :m])):
        h = h.copy()
        h[:n_joints] = np.nan
        big_h = big_h.copy()
        big_h[:n_joints, :m] = 0.0
        return h, big_h, "Jacobian of G not finite"
    if not np.all(np.isfinite(h[:n_joints])):
        return h, big_h, "G not finite"
    return h, big_h, ""


def _q_scale(params: SSHCParams, state: SSHCState) -> tuple[float, FloatArray | None]:
    settings = params.adaptive
    if settings is None:
        return 1.0, None
    m = params.n_controls
    monitor = np.zeros(m) if state.monitor is None else state.monitor
    _h, big_h, fault = _model(params, state.belief.x)
    if fault:
        return 1.0, monitor
    return noise_scale(settings, params.dt, monitor, big_h[: params.n_joints, :m], params.r_f_cho), monitor


def robust_step(
    params: SSHCParams,
    settings: RobustSettings,
    state: RobustState,
    feedback: FloatArray,
    commands: FloatArray,
    feedback_mask: BoolArray | None = None,
) -> tuple[RobustState, UpdateDiagnostics]:
    """Predict and update once, dropping missing rows and gating the feedback block.

    Parameters
    ----------
    params : SSHCParams
    settings : RobustSettings
    state : RobustState
        State after step k-1.
    feedback : ndarray, shape (N,)
        ``p'_f[k]``; NaN marks a missing reading.
    commands : ndarray, shape (L, M)
        The command window after shifting in ``v_c[k]`` (oldest first); NaN marks a missing one.
    feedback_mask : ndarray of bool, shape (N,), optional
        Joints the caller allows (dead or stuck sensors False); all by default.

    Returns
    -------
    (RobustState, UpdateDiagnostics)
        The joint command is not formed here: see :func:`~sshc.estimation.ekf.joint_command`.

    Notes
    -----
    With every row present, nothing gated and ``S`` factorisable, the update is exactly
    :func:`~sshc.estimation.ekf.condition_on`, so the result equals
    :func:`~sshc.estimation.ekf.sshc_step`'s.
    """
    n_joints, m = params.n_joints, params.n_controls
    scale, monitor = _q_scale(params, state.filter)
    prior = predict(params, state.filter.belief, scale)
    h, big_h, fault = _model(params, prior.x)
    z = np.concatenate([feedback, commands.ravel()])
    innovation = z - h
    valid = np.isfinite(innovation)
    if feedback_mask is not None:
        valid[:n_joints] &= feedback_mask
    missing = tuple(int(i) for i in np.flatnonzero(~valid[:n_joints]))
    jac = big_h[:n_joints, :m]
    s_f = jac @ prior.P[:m, :m] @ jac.T + params.r_f
    gate = gate_feedback(
        settings, innovation[:n_joints], s_f, valid[:n_joints], state.joint_run, state.block_run
    )
    valid[:n_joints] = gate.accepted
    r_scale = None
    if gate.weighted:
        r_scale = np.ones(params.n_measurement)
        r_scale[:n_joints] = np.sqrt(gate.r_scale)
    jitter, skipped, repaired = 0.0, False, False
    posterior: GaussianState | None = None
    if r_scale is None and np.all(valid):
        posterior = condition_on(params, prior, innovation, big_h)
        if not (np.all(np.isfinite(posterior.x)) and np.all(np.isfinite(posterior.P))):
            posterior = None
    if posterior is None:
        posterior, jitter, skipped, repaired = masked_condition_on(
            prior,
            innovation,
            big_h,
            params.R,
            valid,
            r_scale=r_scale,
            jitter=settings.jitter,
            inflation=settings.inflation,
            fallback=10.0 * params.Q,
        )
    posterior = _constrain(params, posterior)
    if monitor is not None and params.adaptive is not None:
        used = np.where(valid[:n_joints], innovation[:n_joints], 0.0)
        monitor = next_monitor(params.adaptive, params.dt, monitor, jac, used, params.r_f_cho)
    new = RobustState(SSHCState(posterior, commands, monitor), gate.joint_run, gate.block_run)
    diag = UpdateDiagnostics(
        nis=gate.nis,
        nis_dof=gate.nis_dof,
        nis_threshold=gate.nis_threshold,
        block_gated=gate.block_gated,
        gated_joints=gate.gated,
        weighted_joints=gate.weighted,
        readmitted_joints=gate.readmitted,
        missing_feedback=missing,
        missing_commands=int(np.count_nonzero(~np.isfinite(commands))),
        jitter=jitter,
        update_skipped=skipped,
        covariance_repaired=repaired,
        model_fault=fault,
    )
    return new, diag


def _constrain(params: SSHCParams, belief: GaussianState) -> GaussianState:
    if not params.constrain_to_box:
        return belief
    m = params.n_controls
    box = params.synergy.control_box
    if box.contains(belief.x[:m]):
        return belief
    x = belief.x.copy()
    x[:m] = box.clip(x[:m])
    return GaussianState(x, belief.P)
