"""The synergy-map interface: G maps a control-space position p (M,) to joint angles q (N,) (Eq. 1)."""

from __future__ import annotations

import abc
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from sshc._validate import FloatArray, as_vector

__all__ = ["Box", "SynergyMap", "forward_difference_jacobian"]


@dataclass(frozen=True)
class Box:
    """An axis-aligned box ``lower <= x <= upper``; both arrays have shape ``(dim,)``."""

    lower: FloatArray
    upper: FloatArray

    def __post_init__(self) -> None:
        lower = as_vector("Box.lower", self.lower, finite=False)
        upper = as_vector("Box.upper", self.upper, lower.shape[0], finite=False)
        if np.any(np.isnan(lower)) or np.any(np.isnan(upper)):
            raise ValueError("Box: bounds must not be NaN")
        if np.any(lower > upper):
            bad = np.flatnonzero(lower > upper).tolist()
            raise ValueError(f"Box: lower > upper at indices {bad}")
        lower.flags.writeable = False
        upper.flags.writeable = False
        object.__setattr__(self, "lower", lower)
        object.__setattr__(self, "upper", upper)

    @property
    def dim(self) -> int:
        """Number of coordinates."""
        return int(self.lower.shape[0])

    def clip(self, x: FloatArray) -> FloatArray:
        """Return ``x`` clipped into the box (works on ``(dim,)`` and ``(..., dim)``)."""
        return np.clip(x, self.lower, self.upper)

    def contains(self, x: FloatArray, tol: float = 0.0) -> bool:
        """True if every coordinate of ``x`` lies inside the box widened by ``tol``."""
        return bool(np.all(x >= self.lower - tol) and np.all(x <= self.upper + tol))

    @classmethod
    def uniform(cls, dim: int, lower: float, upper: float) -> Box:
        """A box with the same bounds on every coordinate."""
        return cls(np.full(dim, float(lower)), np.full(dim, float(upper)))


class SynergyMap(abc.ABC):
    """A differentiable map ``G: R^M -> R^N`` from control space to joint space.

    Subclasses provide :meth:`__call__`, the dimensions, the control-space box and the joint limits.
    What else a map can do it says itself, and every estimator asks it rather than its class:

    - :meth:`affine` returns ``(q0, W)`` when ``G(p) = q0 + W p`` everywhere (then the Jacobian is
      the constant ``W`` and the filter's fast paths apply), else ``None``;
    - :meth:`jacobian` is ``dG/dp``: forward differences by default (the one place they are
      written), an analytic one where a subclass overrides it;
    - :meth:`evaluate_batch` and :meth:`jacobian_batch` work on a leading batch axis (defaults loop);
      :meth:`linearise_batch` gives both at once, for maps that share work between them.
    """

    #: Relative step of the default forward-difference :meth:`jacobian`.
    difference_step: float = 1e-6

    #: Names of the N joints, in the order of G's output.
    joint_names: tuple[str, ...]

    @property
    @abc.abstractmethod
    def n_controls(self) -> int:
        """M, the dimension of the control space."""

    @property
    @abc.abstractmethod
    def n_joints(self) -> int:
        """N, the number of joints."""

    @property
    @abc.abstractmethod
    def control_box(self) -> Box:
        """Bounds of the control-space position p, shape ``(M,)`` each."""

    @property
    @abc.abstractmethod
    def joint_limits(self) -> Box:
        """Joint limits, shape ``(N,)`` each, in the units of G's output."""

    @abc.abstractmethod
    def __call__(self, p: FloatArray) -> FloatArray:
        """Evaluate ``q = G(p)``: ``p`` of shape ``(M,)`` to ``q`` of shape ``(N,)``."""

    def affine(self) -> tuple[FloatArray, FloatArray] | None:
        """``(q0, W)`` of shapes ``(N,)`` and ``(N, M)`` if ``G(p) = q0 + W p`` for every p, else None."""
        return None

    def stays_within_limits(self) -> bool:
        """True if ``G`` maps the whole control box inside the joint limits.

        An affine map is checked at the corners of its (finite) box, which bound it there; any
        other map cannot tell and says False unless it overrides this.
        """
        affine = self.affine()
        box = self.control_box
        if affine is None or not (np.all(np.isfinite(box.lower)) and np.all(np.isfinite(box.upper))):
            return False
        m = self.n_controls
        if m > 16:  # 2^M corners; a box of this many dimensions is not checked corner by corner
            return False
        corners = np.array(
            [[box.upper[i] if (c >> i) & 1 else box.lower[i] for i in range(m)] for c in range(2**m)]
        )
        q = corners @ affine[1].T + affine[0]
        limits = self.joint_limits
        return bool(np.all(q >= limits.lower - 1e-12) and np.all(q <= limits.upper + 1e-12))

    def jacobian(self, p: FloatArray) -> FloatArray:
        """``dG/dp`` at ``p`` ``(M,)``, shape ``(N, M)``: forward differences unless overridden."""
        value = np.asarray(self(p), dtype=np.float64)
        return forward_difference_jacobian(self, p, value, self.difference_step)

    def jacobian_batch(self, p: FloatArray) -> FloatArray:
        """``dG/dp`` at each row of ``p`` ``(B, M)``, shape ``(B, N, M)`` (the default loops)."""
        if p.shape[0] == 0:
            return np.empty((0, self.n_joints, self.n_controls))
        return np.stack([np.asarray(self.jacobian(row), dtype=np.float64) for row in p])

    def linearise_batch(self, p: FloatArray) -> tuple[FloatArray, FloatArray]:
        """``G`` ``(B, N)`` and ``dG/dp`` ``(B, N, M)`` at each row of ``p`` ``(B, M)``.

        The same numbers as :meth:`evaluate_batch` and :meth:`jacobian_batch` (the default calls
        them); a map whose value and derivative share work overrides it.
        """
        return self.evaluate_batch(p), self.jacobian_batch(p)

    def evaluate_batch(self, p: FloatArray) -> FloatArray:
        """Evaluate G on a batch: ``p`` of shape ``(B, M)`` to ``(B, N)``.

        The default loops over the batch; vectorised maps override it.
        """
        return np.stack([self(row) for row in p]) if p.shape[0] else np.empty((0, self.n_joints))

    def check_position(self, p: ArrayLike, name: str = "p") -> FloatArray:
        """Return ``p`` as a finite ``(M,)`` float64 vector or raise a ``ValueError`` naming it."""
        return as_vector(name, p, self.n_controls)


def forward_difference_jacobian(
    g: SynergyMap, p: FloatArray, g_at_p: FloatArray, step: float = 1e-6
) -> FloatArray:
    """Numerical Jacobian of ``g`` at ``p`` by forward differences: M evaluations of G.

    ``g_at_p`` is ``g(p)``, which the caller has already computed for the measurement
    prediction, so differentiating costs exactly M more evaluations.

    Parameters
    ----------
    g : SynergyMap
        The map to differentiate.
    p : ndarray, shape (M,)
        Where to differentiate.
    g_at_p : ndarray, shape (N,)
        ``g(p)``.
    step : float
        Relative step; the absolute step on coordinate i is ``step * max(1, |p_i|)``.

    Returns
    -------
    ndarray, shape (N, M)
    """
    m = p.shape[0]
    jac = np.empty((g_at_p.shape[0], m))
    for i in range(m):
        h = step * max(1.0, abs(float(p[i])))
        shifted = p.copy()
        shifted[i] += h
        # Dividing by the step actually taken (after rounding) keeps the quotient exact for linear G.
        h_taken = shifted[i] - p[i]
        jac[:, i] = (g(shifted) - g_at_p) / h_taken
    return jac
