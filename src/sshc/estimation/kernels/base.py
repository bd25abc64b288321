"""The kernel protocol: what every implementation of the SSHC's predict and condition-on offers.

A kernel computes Eq. 10-16 for B members over a :class:`~sshc.estimation.plan.FilterPlan` and a
:class:`~sshc.estimation.layout.FilterState`: :meth:`Kernel.predict` (Eq. 10-11, with an optional
per-group factor on ``Q_p``) and :meth:`Kernel.condition_on` (Eq. 12-16, on the rows a
:class:`Measurement` marks valid, with an optional per-group factor on the feedback noise sd).
Everything else (the command window, the box, Eq. 18-19, features) is the filter's
(:mod:`sshc.estimation.filter`), so a kernel is small and can be checked against the reference
on identical inputs (:mod:`sshc.estimation.kernels.conformance`).

Each kernel says what it supports in :attr:`Kernel.supports`, a set of :data:`CAPABILITIES`.
"""

from __future__ import annotations

from typing import Any, NamedTuple, Protocol

import numpy as np

from sshc._validate import BoolArray, FloatArray
from sshc.estimation.layout import FilterState
from sshc.estimation.plan import FilterPlan

__all__ = [
    "CAPABILITIES",
    "FeedbackPrecision",
    "FusedStep",
    "Kernel",
    "Linearisation",
    "Measurement",
    "Posterior",
    "Prior",
]

#: What a kernel may support: maps that are not affine, shared covariance groups, missing feedback
#: components, missing command entries, and per-step noise scaling (``Q_p`` and ``R_f`` factors).
CAPABILITIES = frozenset(
    {"nonlinear_map", "shared_layout", "missing_feedback", "missing_commands", "noise_scaling"}
)


class Prior(NamedTuple):
    """Predicted means ``x`` (B, n) and covariances ``P`` (G, n, n); ``token`` is the kernel's own."""

    x: FloatArray
    P: FloatArray
    token: Any = None


class Linearisation(NamedTuple):
    """``G`` and ``dG/dp`` at the predicted positions: ``value`` (B, N), ``jacobian`` (B, N, M)."""

    value: FloatArray
    jacobian: FloatArray


class Measurement(NamedTuple):
    """One step's measurement ``z = [p'_f, command window]`` and which rows of it are used.

    Attributes
    ----------
    feedback : ndarray, shape (B, N)
        Joint feedback; entries outside ``feedback_valid`` are finite placeholders.
    window : ndarray, shape (B, L M)
        The command window after this step's command, oldest first, flattened.
    feedback_valid : ndarray of bool, shape (G, N), or None
        Feedback rows each group uses (None: all).
    window_valid : ndarray of bool, shape (G, L M), or None
        Command rows each group uses (None: all).
    r_scale : ndarray, shape (G, N), or None
        Factors on the feedback noise standard deviations (None: 1).
    nis : bool
        Whether the posterior's ``feedback_nis`` is wanted (a kernel may leave it 0 otherwise).
    """

    feedback: FloatArray
    window: FloatArray
    feedback_valid: BoolArray | None = None
    window_valid: BoolArray | None = None
    r_scale: FloatArray | None = None
    nis: bool = True


class FeedbackPrecision(NamedTuple):
    """``S_f^-1``, the inverse of one member's feedback innovation covariance
    ``S_f = J P_pp J^T + R_f``, in the form a kernel had it at no cost: the whitener ``L_f^-1``
    (``L_f L_f^T = S_f``), or, for uncorrelated feedback noise ``R_f = diag(variance)``, the
    low-rank form ``S_f^-1 = R_f^-1 - U K U^T`` with ``U = R_f^-1 J`` (N, M) and ``K`` (M, M)."""

    whitener: FloatArray | None = None
    variance: FloatArray | None = None
    u: FloatArray | None = None
    k: FloatArray | None = None

    def solve_and_diagonal(self, innovation: FloatArray) -> tuple[FloatArray, FloatArray]:
        """``S_f^-1 e`` and the diagonal of ``S_f^-1``, both (N,), for ``innovation`` ``e`` (N,)."""
        if self.whitener is not None:
            w = self.whitener
            return (w @ innovation) @ w, np.einsum("ij,ij->j", w, w)
        assert self.variance is not None and self.u is not None and self.k is not None
        u = self.u
        uk = u @ self.k
        solved = innovation / self.variance - uk @ (u.T @ innovation)
        return solved, 1.0 / self.variance - (uk * u).sum(axis=1)


class Posterior(NamedTuple):
    """Updated means ``x`` (B, n) and covariances ``P`` (G, n, n); ``feedback_nis`` (B,) is each
    member's normalised innovation squared of the feedback rows it used (0 with none).

    ``feedback_precision``, when a kernel has it at no cost, is ``S_f^-1`` of the one member of a
    single covariance group using every feedback row, unscaled (else None): the innovation gate's
    test reads it instead of forming and inverting ``S_f`` again."""

    x: FloatArray
    P: FloatArray
    feedback_nis: FloatArray
    feedback_precision: FeedbackPrecision | None = None


class FusedStep(NamedTuple):
    """A whole step of the filter (Eq. 8-19) in one pass, as a kernel's optional ``fused_step``
    returns it: the same numbers as the predict, condition-on, box projection and output.

    Attributes
    ----------
    state : FilterState
        The new state (its positions projected onto the box).
    position, joint_command : ndarray, shapes (B, M), (B, N)
        Eq. 19 and Eq. 18 at the new state.
    prior : Prior
        The prediction.
    window : ndarray, shape (B, L M)
        The new command windows, flattened.
    feedback_nis : ndarray, shape (B,)
        As :attr:`Posterior.feedback_nis` when asked for, zeros otherwise.
    """

    state: FilterState
    position: FloatArray
    joint_command: FloatArray
    prior: Prior
    window: FloatArray
    feedback_nis: FloatArray


class Kernel(Protocol):
    """An implementation of the SSHC's predict and condition-on (see the module docstring)."""

    name: str
    supports: frozenset[str]

    def predict(self, plan: FilterPlan, state: FilterState, q_scale: FloatArray | None) -> Prior:
        """Eq. 10-11: ``x = F x``; ``P = F P F^T + Q`` with ``Q_p`` times ``q_scale`` ``(G,)``."""
        ...

    def condition_on(
        self,
        plan: FilterPlan,
        state: FilterState,
        prior: Prior,
        measurement: Measurement,
        linearisation: Linearisation | None,
    ) -> Posterior:
        """Eq. 12-16 on the valid rows. ``linearisation`` is given for maps that are not affine."""
        ...
