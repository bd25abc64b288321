"""Default SSHC tuning, and how it is derived (see the README's "Tuning" section)."""

from __future__ import annotations

import numpy as np

from sshc._validate import FloatArray, as_positive
from sshc.estimation.model import SSHCParams, Transition
from sshc.synergy.base import SynergyMap
from sshc.synergy.limited import JointLimitedSynergy

__all__ = [
    "DEFAULT_ADAPTIVE_Q_P_SCALE",
    "DEFAULT_Q_P_SCALE",
    "DEFAULT_Q_V",
    "DEFAULT_R_C",
    "default_params",
    "joint_isotropic_position_noise",
]

#: Position process-noise scale: the compliance knob (larger = the hand yields sooner along the
#: manifold, and drifts more under feedback noise).
DEFAULT_Q_P_SCALE = 1e-4
#: Nominal position process-noise scale of the adaptive SSHC: stiffer than the fixed one, since
#: sustained deviations raise ``Q_p`` on their own (:mod:`sshc.estimation.adaptive`).
DEFAULT_ADAPTIVE_Q_P_SCALE = 1e-5
#: Velocity process-noise variance per control dimension, (units/s)^2.
DEFAULT_Q_V = 1e-2
#: Command-velocity noise variance, (units/s)^2: commands are trusted far more than feedback.
DEFAULT_R_C = 1e-2


def joint_isotropic_position_noise(synergy: SynergyMap, scale: float) -> FloatArray:
    """``Q_p = scale * (J^T J)^-1`` with ``J = dG/dp`` at the centre of the control box, (M, M).

    A disturbance that is isotropic in joint space, seen in control space, has this covariance.
    With it every control direction yields to a push at about the same rate however many joints
    it moves; with an isotropic ``Q_p`` a direction seen by many joints (dimension 1 of the
    paper's map) yields much sooner than one seen by a single joint (dimension 2).
    """
    as_positive("scale", scale)
    box = synergy.control_box
    centre = 0.5 * (np.clip(box.lower, -1e6, 1e6) + np.clip(box.upper, -1e6, 1e6))
    jac = np.asarray(synergy.jacobian(centre), dtype=np.float64)
    gram = jac.T @ jac
    # Solve rather than invert: (J^T J) X = I.
    q = scale * np.linalg.solve(gram, np.eye(synergy.n_controls))
    return 0.5 * (q + q.T)


def default_params(
    synergy: SynergyMap,
    *,
    feedback_variance: float,
    q_p_scale: float | None = None,
    q_v: float = DEFAULT_Q_V,
    r_c: float = DEFAULT_R_C,
    transition: Transition = "shift",
    dt: float = 0.02,
    d_f: int = 1,
    d_c: int = 3,
    respect_joint_limits: bool | None = None,
) -> SSHCParams:
    """The project's default SSHC for ``synergy``: ``R_f`` is the feedback noise variance times I.

    ``feedback_variance`` is required: the variance of the joint feedback noise, in the squared
    units of ``G``'s output (rad^2 on a real hand, e.g. ``0.05**2`` for encoders of sd 0.05 rad;
    the paper's normalised three-finger hand uses 0.3). A map that can leave its joint limits
    inside its control box is used as the hand shows it,
    :class:`~sshc.synergy.limited.JointLimitedSynergy`, where ``respect_joint_limits`` says so: a
    joint at its limit then stops carrying information instead of reading as an object that winds
    the estimate up. ``None`` (the default) does so for maps that are not affine (ROC tables,
    learned maps: the MPL hand's trap) and keeps affine maps as they are (the paper's filter, whose
    fast paths need the affine map); ``True`` wraps every map that can leave its limits, ``False``
    none.

    ``q_p_scale`` is given relative to the paper's noise variance 0.3 and scaled with
    ``feedback_variance``, so that the compliance time constant (set by ``Q_p / R_f``) is the
    same at every noise level; ``None`` takes :data:`DEFAULT_Q_P_SCALE` (a controller with
    adaptive process noise, :class:`~sshc.features.adaptive.AdaptiveProcessNoise`, is stiffer:
    :data:`DEFAULT_ADAPTIVE_Q_P_SCALE`).
    """
    if q_p_scale is None:
        q_p_scale = DEFAULT_Q_P_SCALE
    as_positive("feedback_variance", feedback_variance)
    if respect_joint_limits is not None and not isinstance(respect_joint_limits, bool):
        raise ValueError(f"respect_joint_limits: must be True, False or None, got {respect_joint_limits!r}")
    wrap = synergy.affine() is None if respect_joint_limits is None else respect_joint_limits
    if wrap and not synergy.stays_within_limits():
        synergy = JointLimitedSynergy(synergy)
    m, n = synergy.n_controls, synergy.n_joints
    return SSHCParams(
        synergy,
        q_p=joint_isotropic_position_noise(synergy, q_p_scale * feedback_variance / 0.3),
        q_v=np.eye(m) * q_v,
        r_f=np.eye(n) * feedback_variance,
        r_c=np.eye(m) * r_c,
        dt=dt,
        d_f=d_f,
        d_c=d_c,
        transition=transition,
    )
