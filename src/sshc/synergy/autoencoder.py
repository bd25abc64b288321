"""A small nonlinear synergy space: a tanh autoencoder whose decoder is a smooth synergy map.

:func:`fit_nonlinear` trains it on postures (rows of an ``(S, N)`` array in radians); the
linear alternative (PCA eigengrasps) and the comparison of the two are in :mod:`sshc.synergy.fit`.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike
from scipy.optimize import least_squares, minimize

from sshc._validate import FloatArray
from sshc.synergy.base import Box, SynergyMap

__all__ = ["AutoencoderSynergy", "as_postures", "checked_dims", "fit_nonlinear"]


def as_postures(postures: ArrayLike, min_rows: int = 2) -> FloatArray:
    """``postures`` as an ``(S, N)`` float64 array of finite rows, at least ``min_rows`` of them."""
    x = np.array(postures, dtype=np.float64)
    if x.ndim != 2 or x.shape[0] < min_rows or x.shape[1] < 1:
        raise ValueError(f"postures: expected an (S>={min_rows}, N) array, got shape {x.shape}")
    if not np.all(np.isfinite(x)):
        raise ValueError(
            f"postures: non-finite entries in rows {np.flatnonzero(~np.isfinite(x).all(1)).tolist()}"
        )
    return x


def checked_dims(n_dims: int, limit: int) -> int:
    """``n_dims`` as an int in ``1..limit`` (else ``ValueError``)."""
    if isinstance(n_dims, bool) or not isinstance(n_dims, (int, np.integer)) or not 1 <= n_dims <= limit:
        raise ValueError(f"n_dims: must be an integer in 1..{limit}, got {n_dims!r}")
    return int(n_dims)


def _layer_shapes(n: int, m: int, h: int) -> tuple[tuple[int, ...], ...]:
    # Encoder N -> H (tanh) -> M, decoder M -> H (tanh) -> N.
    return ((n, h), (h,), (h, m), (m,), (m, h), (h,), (h, n), (n,))


def _unpack(theta: FloatArray, shapes: tuple[tuple[int, ...], ...]) -> list[FloatArray]:
    out, start = [], 0
    for shape in shapes:
        size = int(np.prod(shape))
        out.append(theta[start : start + size].reshape(shape))
        start += size
    return out


def _loss_and_grad(
    theta: FloatArray, shapes: tuple[tuple[int, ...], ...], y: FloatArray, decay: float
) -> tuple[float, FloatArray]:
    """Mean squared reconstruction error (summed over joints) plus weight decay, and its gradient."""
    w1, b1, w2, b2, w3, b3, w4, b4 = _unpack(theta, shapes)
    h1 = np.tanh(y @ w1 + b1)
    z = h1 @ w2 + b2
    h2 = np.tanh(z @ w3 + b3)
    err = h2 @ w4 + b4 - y
    loss = float(np.sum(err**2)) / y.shape[0] + decay * float(theta @ theta)
    g_out = 2.0 * err / y.shape[0]
    g_h2 = (g_out @ w4.T) * (1.0 - h2**2)
    g_z = g_h2 @ w3.T
    g_h1 = (g_z @ w2.T) * (1.0 - h1**2)
    grads = (
        y.T @ g_h1,
        g_h1.sum(0),
        h1.T @ g_z,
        g_z.sum(0),
        z.T @ g_h2,
        g_h2.sum(0),
        h2.T @ g_out,
        g_out.sum(0),
    )
    return loss, np.concatenate([g.ravel() for g in grads]) + 2.0 * decay * theta


class AutoencoderSynergy(SynergyMap):
    """The decoder of a trained tanh autoencoder as a synergy map.

    ``G(z) = mean + scale * (tanh(z W3 + b3) W4 + b4)``, smooth (C-infinity) in z with the analytic
    Jacobian ``scale * W4^T diag(1 - h^2) W3^T``. The encoder ``E(q) = tanh(((q - mean)/scale) W1 + b1) W2
    + b2`` gives coordinates of new postures; :meth:`project` refines them by least squares inside
    the control box, which is the bounding box of the training postures' codes. Build it with
    :func:`fit_nonlinear`.
    """

    def __init__(
        self,
        params: Sequence[FloatArray],
        mean: FloatArray,
        scale: float,
        control_box: Box,
        joint_limits: Box,
        joint_names: Sequence[str] | None = None,
    ) -> None:
        self._w1, self._b1, self._w2, self._b2, self._w3, self._b3, self._w4, self._b4 = (
            np.array(p, dtype=np.float64) for p in params
        )
        self._mean = np.array(mean, dtype=np.float64)
        self._scale = float(scale)
        self._box = control_box
        self._limits = joint_limits
        n = self._mean.shape[0]
        self.joint_names = tuple(joint_names) if joint_names is not None else tuple(f"q{i}" for i in range(n))

    @property
    def n_controls(self) -> int:
        return int(self._w3.shape[0])

    @property
    def n_joints(self) -> int:
        return int(self._mean.shape[0])

    @property
    def control_box(self) -> Box:
        return self._box

    @property
    def joint_limits(self) -> Box:
        return self._limits

    def evaluate_batch(self, p: FloatArray) -> FloatArray:
        h = np.tanh(np.asarray(p, dtype=np.float64) @ self._w3 + self._b3)
        return self._mean + self._scale * (h @ self._w4 + self._b4)

    def __call__(self, p: FloatArray) -> FloatArray:
        return self.evaluate_batch(self.check_position(p)[None, :])[0]

    def jacobian(self, p: FloatArray) -> FloatArray:
        h = np.tanh(self.check_position(p) @ self._w3 + self._b3)
        return self._scale * (self._w4.T * (1.0 - h**2)) @ self._w3.T

    def encode(self, q: ArrayLike) -> FloatArray:
        """Encoder coordinates of postures ``(S, N)``, shape ``(S, M)`` (not clipped to the box)."""
        y = (np.asarray(q, dtype=np.float64) - self._mean) / self._scale
        return np.tanh(y @ self._w1 + self._b1) @ self._w2 + self._b2

    def project(self, q: ArrayLike) -> FloatArray:
        """Least-squares coordinates ``argmin_{z in box} |G(z) - q|`` of postures ``(S, N)``, ``(S, M)``.

        Each solve starts from the encoder's coordinates, clipped into the control box.
        """
        q = np.atleast_2d(np.asarray(q, dtype=np.float64))
        lo, hi = self._box.lower, self._box.upper
        start = np.clip(self.encode(q), lo, hi)
        out = np.empty_like(start)
        for i, (row, z0) in enumerate(zip(q, start, strict=True)):
            sol = least_squares(lambda z, r=row: self(z) - r, z0, jac=self.jacobian, bounds=(lo, hi))
            out[i] = sol.x
        return out

    def __repr__(self) -> str:
        return f"AutoencoderSynergy(M={self.n_controls}, N={self.n_joints}, hidden={self._w3.shape[1]})"


def fit_nonlinear(
    postures: ArrayLike,
    n_dims: int,
    *,
    seed: int,
    hidden: int = 32,
    max_iter: int = 500,
    weight_decay: float = 1e-6,
    joint_limits: Box | None = None,
    joint_names: Sequence[str] | None = None,
) -> AutoencoderSynergy:
    """Train a tanh autoencoder ``N -> hidden -> M -> hidden -> N`` on postures and return its decoder.

    Postures are centred on their mean and divided by one overall scale (their RMS deviation), so the
    loss weighs every joint in radians, as the reconstruction RMSE does. All weights are fitted jointly
    by L-BFGS (``scipy.optimize.minimize``) with an analytic gradient, from a Gaussian initialisation
    drawn with ``numpy.random.default_rng(seed)``; the result is deterministic given ``seed``.

    Parameters
    ----------
    postures : array_like, shape (S, N)
    n_dims : int
        M, the control-space dimension.
    seed : int
        Seeds the initial weights.
    hidden : int
        Width of both hidden layers.
    max_iter : int
        L-BFGS iterations.
    weight_decay : float
        Coefficient of the squared-weight penalty.
    joint_limits : Box, optional
        The map's joint limits; by default the bounding box of the postures.
    joint_names : sequence of str, optional

    Returns
    -------
    AutoencoderSynergy
    """
    x = as_postures(postures)
    n = x.shape[1]
    m = checked_dims(n_dims, n)
    mean = x.mean(axis=0)
    scale = float(np.sqrt(np.mean((x - mean) ** 2))) or 1.0
    y = (x - mean) / scale
    shapes = _layer_shapes(n, m, int(hidden))
    rng = np.random.default_rng(seed)
    init = [rng.normal(0.0, 1.0 / np.sqrt(s[0]), s) if len(s) == 2 else np.zeros(s) for s in shapes]
    theta0 = np.concatenate([w.ravel() for w in init])
    res = minimize(
        _loss_and_grad,
        theta0,
        args=(shapes, y, float(weight_decay)),
        jac=True,
        method="L-BFGS-B",
        options={"maxiter": int(max_iter)},
    )
    params = _unpack(np.asarray(res.x, dtype=np.float64), shapes)
    limits = joint_limits if joint_limits is not None else Box(x.min(axis=0), x.max(axis=0))
    probe = AutoencoderSynergy(params, mean, scale, Box.uniform(m, -np.inf, np.inf), limits, joint_names)
    codes = probe.encode(x)
    return AutoencoderSynergy(params, mean, scale, Box(codes.min(0), codes.max(0)), limits, joint_names)
