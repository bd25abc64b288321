"""The SSHC's state-space model: state layout, F, Q and R (paper Eq. 4-9 and 17).

Symbols follow the paper: ``M`` control dimensions, ``N`` joints, ``d_f`` feedback delay and
``d_c`` control delay (samples), ``dt`` the sample interval.

State (Eq. 6), shape ``(n,)`` with ``n = M * (1 + L)`` and ``L = d_f + d_c + 1`` velocity slots::

    x_k = [p[k-d_f], v[k-d_f], v[k-d_f+1], ..., v[k+d_c]]

Measurement (Eq. 9), shape ``(m,)`` with ``m = N + M * L``::

    z_k = [p'_f[k], v_c[k-d_f-d_c], ..., v_c[k]]

so command ``v_c[k-d_f-d_c+j]`` measures velocity slot ``j`` (Eq. 8: ``v_c[k] = v[k+d_c] + eps``).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np
from scipy.linalg import block_diag, cho_factor

from sshc._validate import FloatArray, as_nonnegative_int, as_positive, as_spd_matrix
from sshc.synergy.base import SynergyMap

__all__ = ["TRANSITIONS", "SSHCParams", "Transition", "transition_matrix"]

Transition = Literal["paper", "shift"]
TRANSITIONS: tuple[Transition, ...] = ("paper", "shift")


def transition_matrix(m: int, n_slots: int, dt: float, transition: Transition) -> FloatArray:
    """The state-transition matrix F, shape ``(M*(1+L), M*(1+L))``.

    ``"paper"`` is Eq. 17 as printed: ``p += v[k-d_f] dt`` and every velocity slot is its own
    random walk (identity blocks). ``"shift"`` advances the window with time: slot j takes slot
    j+1 and the newest slot ``v[k+d_c]`` is the random walk.
    """
    if transition not in TRANSITIONS:
        raise ValueError(f"transition: must be one of {TRANSITIONS}, got {transition!r}")
    n = m * (1 + n_slots)
    f = np.zeros((n, n))
    eye = np.eye(m)
    f[:m, :m] = eye
    f[:m, m : 2 * m] = eye * dt
    for j in range(n_slots):
        row = m * (1 + j)
        col = row if transition == "paper" or j == n_slots - 1 else row + m
        f[row : row + m, col : col + m] = eye
    return f


@dataclass(frozen=True)
class SSHCParams:
    """Immutable parameters of the State-Space Hand Controller.

    Parameters
    ----------
    synergy : SynergyMap
        The map G (Eq. 1).
    q_p, q_v : ndarray, shape (M, M)
        Process-noise covariances of position and velocity (Eq. 4, 5).
    r_f : ndarray, shape (N, N)
        Covariance of the joint feedback noise (Eq. 7).
    r_c : ndarray, shape (M, M)
        Covariance of the command-velocity noise (Eq. 8).
    dt : float
        Sample interval in seconds.
    d_f, d_c : int
        Feedback and control delays in samples.
    transition : {"paper", "shift"}
        Velocity-slot transition model; see :func:`transition_matrix`.
    clip_output : bool
        Clip the joint command to G's joint limits (the servo cannot go beyond them anyway).
    constrain_to_box : bool
        Keep the position estimate and the output position inside G's control-space box (the
        estimate is projected onto the box after each update). Off, the filter is the paper's
        unconstrained EKF; on, the controller cannot wind up past the edges of the control space
        where the joint limits hide the state from the feedback.

    Use :meth:`from_variances` for the common case of isotropic covariances.
    Derived matrices (``F``, ``Q``, ``R``) are computed once here and are read-only.
    """

    synergy: SynergyMap
    q_p: FloatArray
    q_v: FloatArray
    r_f: FloatArray
    r_c: FloatArray
    dt: float = 0.02
    d_f: int = 1
    d_c: int = 3
    transition: Transition = "shift"
    clip_output: bool = True
    constrain_to_box: bool = True
    F: FloatArray = field(init=False, repr=False, compare=False)
    Q: FloatArray = field(init=False, repr=False, compare=False)
    R: FloatArray = field(init=False, repr=False, compare=False)
    r_f_cho: tuple[FloatArray, bool] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if not isinstance(self.synergy, SynergyMap):
            raise ValueError(f"synergy: expected a SynergyMap, got {type(self.synergy).__name__}")
        m, n = self.synergy.n_controls, self.synergy.n_joints
        if m < 1 or n < 1:
            raise ValueError(f"synergy: needs M >= 1 and N >= 1, got M={m}, N={n}")
        probe = np.asarray(self.synergy(self.synergy.control_box.clip(np.zeros(m))), dtype=np.float64)
        if probe.shape != (n,):
            raise ValueError(f"synergy: G returned shape {probe.shape}, expected ({n},) for N={n}")
        checked: dict[str, Any] = {
            "q_p": as_spd_matrix("q_p", self.q_p, m),
            "q_v": as_spd_matrix("q_v", self.q_v, m),
            "r_f": as_spd_matrix("r_f", self.r_f, n),
            "r_c": as_spd_matrix("r_c", self.r_c, m),
            "dt": as_positive("dt", self.dt),
            "d_f": as_nonnegative_int("d_f", self.d_f),
            "d_c": as_nonnegative_int("d_c", self.d_c),
        }
        for name in ("clip_output", "constrain_to_box"):
            if not isinstance(getattr(self, name), bool):
                raise ValueError(f"{name}: must be True or False, got {getattr(self, name)!r}")
        if self.transition not in TRANSITIONS:
            raise ValueError(f"transition: must be one of {TRANSITIONS}, got {self.transition!r}")
        for name, value in checked.items():
            if isinstance(value, np.ndarray):
                value.flags.writeable = False
            object.__setattr__(self, name, value)
        n_slots = checked["d_f"] + checked["d_c"] + 1
        f = transition_matrix(m, n_slots, checked["dt"], self.transition)
        q = block_diag(checked["q_p"], *([checked["q_v"]] * n_slots))  # Eq. 6
        r = block_diag(checked["r_f"], *([checked["r_c"]] * n_slots))  # Eq. 9
        for name, value in (("F", f), ("Q", q), ("R", r)):
            value.flags.writeable = False
            object.__setattr__(self, name, value)
        r_f_cho = cho_factor(checked["r_f"], lower=True)
        r_f_cho[0].flags.writeable = False
        object.__setattr__(self, "r_f_cho", r_f_cho)

    @classmethod
    def from_variances(
        cls,
        synergy: SynergyMap,
        *,
        q_p: float,
        q_v: float,
        r_f: float,
        r_c: float,
        **kwargs: object,
    ) -> SSHCParams:
        """Parameters with scalar variances times identity for Q_p, Q_v, R_f and R_c.

        Remaining keyword arguments (``dt``, ``d_f``, ``d_c``, ``transition``, ...) pass through.
        """
        m, n = synergy.n_controls, synergy.n_joints
        for name, value in (("q_p", q_p), ("q_v", q_v), ("r_f", r_f), ("r_c", r_c)):
            as_positive(name, value)
        return cls(
            synergy,
            q_p=np.eye(m) * q_p,
            q_v=np.eye(m) * q_v,
            r_f=np.eye(n) * r_f,
            r_c=np.eye(m) * r_c,
            **kwargs,  # type: ignore[arg-type]
        )

    @property
    def n_controls(self) -> int:
        """M."""
        return self.synergy.n_controls

    @property
    def n_joints(self) -> int:
        """N."""
        return self.synergy.n_joints

    @property
    def n_slots(self) -> int:
        """L = d_f + d_c + 1, the number of velocity slots in the state."""
        return self.d_f + self.d_c + 1

    @property
    def n_state(self) -> int:
        """n = M (1 + L)."""
        return self.n_controls * (1 + self.n_slots)

    @property
    def n_measurement(self) -> int:
        """m = N + M L."""
        return self.n_joints + self.n_controls * self.n_slots
