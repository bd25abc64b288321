"""Synergy spaces learned from postures: PCA eigengrasps and a small nonlinear autoencoder.

The postures are rows of an ``(S, N)`` array in radians, e.g. sampled from ROC tables with
:func:`sample_roc_postures`. :func:`fit_pca` gives the linear map of Eq. 1 (mean posture plus the
top-M principal directions); :func:`fit_nonlinear` (from :mod:`sshc.synergy.autoencoder`, re-exported)
trains a tanh autoencoder whose decoder is a smooth synergy map; :func:`compare_pca_nonlinear`
measures both on held-out postures.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike

from sshc._validate import FloatArray
from sshc.synergy.autoencoder import AutoencoderSynergy, as_postures, checked_dims, fit_nonlinear
from sshc.synergy.base import Box
from sshc.synergy.eigengrasp import EigenGraspSet
from sshc.synergy.linear import LinearSynergy
from sshc.synergy.roc import RocSynergy, RocTable

__all__ = [
    "AutoencoderSynergy",
    "ComparisonRow",
    "PCAFit",
    "VarianceRow",
    "compare_pca_nonlinear",
    "fit_nonlinear",
    "fit_pca",
    "pca_variance_table",
    "roc_benchmark",
    "sample_roc_postures",
]


@dataclass(frozen=True, eq=False)
class PCAFit:
    """The top-M principal directions of a posture set.

    Attributes
    ----------
    mean : ndarray, shape (N,)
        Mean posture, the origin of the synergy space.
    components : ndarray, shape (M, N)
        Orthonormal principal directions, by decreasing variance.
    explained_variance : ndarray, shape (M,)
        Sample variance (``ddof=1``) along each component.
    explained_variance_ratio : ndarray, shape (M,)
        Fraction of the total variance along each component.
    score_range : ndarray, shape (M, 2)
        ``(min, max)`` of the training postures' scores per component.
    """

    mean: FloatArray
    components: FloatArray
    explained_variance: FloatArray
    explained_variance_ratio: FloatArray
    score_range: FloatArray

    @property
    def n_dims(self) -> int:
        """M, the number of components."""
        return int(self.components.shape[0])

    def encode(self, q: ArrayLike) -> FloatArray:
        """Scores (least-squares coordinates) of postures ``(S, N)``, shape ``(S, M)``."""
        return (np.asarray(q, dtype=np.float64) - self.mean) @ self.components.T

    def decode(self, z: ArrayLike) -> FloatArray:
        """Postures ``(S, N)`` from scores ``(S, M)``."""
        return self.mean + np.asarray(z, dtype=np.float64) @ self.components

    def to_eigengrasps(self) -> EigenGraspSet:
        """The fit as eigengrasps: origin = mean, eigenvalues = variances, limits = score range."""
        return EigenGraspSet(self.mean, self.components, self.explained_variance, self.score_range)

    def to_synergy(self, joint_limits: Box, joint_names: Sequence[str] | None = None) -> LinearSynergy:
        """A :class:`LinearSynergy` with the training score range as its control box."""
        box = Box(self.score_range[:, 0], self.score_range[:, 1])
        return LinearSynergy(self.mean, self.components.T, box, joint_limits, joint_names)


def fit_pca(postures: ArrayLike, n_dims: int) -> PCAFit:
    """Principal component analysis of postures.

    Parameters
    ----------
    postures : array_like, shape (S, N)
    n_dims : int
        M, the number of components to keep (1..min(S, N)).

    Returns
    -------
    PCAFit
        Component signs are fixed so that each component's largest-magnitude entry is positive.
    """
    x = as_postures(postures)
    m = checked_dims(n_dims, min(x.shape))
    mean = x.mean(axis=0)
    _, s, vt = np.linalg.svd(x - mean, full_matrices=False)
    comps = vt[:m] * np.sign(vt[np.arange(m), np.argmax(np.abs(vt[:m]), axis=1)])[:, None]
    var = s**2 / (x.shape[0] - 1)
    total = float(var.sum())
    scores = (x - mean) @ comps.T
    return PCAFit(
        mean=mean,
        components=comps,
        explained_variance=var[:m].copy(),
        explained_variance_ratio=var[:m] / total if total > 0 else np.zeros(m),
        score_range=np.column_stack([scores.min(axis=0), scores.max(axis=0)]),
    )


def sample_roc_postures(
    tables: Mapping[str, RocTable] | Sequence[RocTable], n_per_table: int, rng: np.random.Generator
) -> FloatArray:
    """Postures of the 20 MPL hand joints at uniform random positions of every ROC table.

    Parameters
    ----------
    tables : mapping of name to RocTable, or sequence of RocTable
    n_per_table : int
        Positions drawn uniformly in [0, 1] per table; postures by linear interpolation.
    rng : numpy.random.Generator

    Returns
    -------
    ndarray, shape (len(tables) * n_per_table, 20)
        Table-major: the first ``n_per_table`` rows come from the first table.
    """
    items = list(tables.values()) if isinstance(tables, Mapping) else list(tables)
    if not items or n_per_table < 1:
        raise ValueError("sample_roc_postures: needs at least one table and n_per_table >= 1")
    return np.concatenate(
        [RocSynergy(t).evaluate_batch(rng.uniform(0.0, 1.0, size=(n_per_table, 1))) for t in items]
    )


class VarianceRow(NamedTuple):
    """One row of :func:`pca_variance_table`."""

    n_dims: int
    ratio: float
    cumulative: float


class ComparisonRow(NamedTuple):
    """One row of :func:`compare_pca_nonlinear`: held-out RMSE in the postures' units."""

    n_dims: int
    pca_rmse: float
    nonlinear_rmse: float


def pca_variance_table(postures: ArrayLike, max_dims: int = 6) -> tuple[VarianceRow, ...]:
    """Explained-variance ratio of PCA component M and of the first M together, for M = 1..max_dims."""
    fit = fit_pca(postures, max_dims)
    cum = np.cumsum(fit.explained_variance_ratio)
    return tuple(
        VarianceRow(i + 1, float(r), float(c))
        for i, (r, c) in enumerate(zip(fit.explained_variance_ratio, cum, strict=True))
    )


def compare_pca_nonlinear(
    postures: ArrayLike,
    dims: Sequence[int] = (2, 3),
    *,
    seed: int,
    test_fraction: float = 0.2,
    project: bool = True,
) -> tuple[ComparisonRow, ...]:
    """Held-out reconstruction RMSE of PCA and of :func:`fit_nonlinear` at each M in ``dims``.

    The postures are shuffled with ``default_rng(seed)`` and split; both models are fitted on the
    first ``1 - test_fraction`` and evaluated on the rest. PCA codes a test posture by orthogonal
    projection; the nonlinear map by :meth:`AutoencoderSynergy.project` if ``project`` is true,
    otherwise by its encoder alone. RMSE is over all joints and test postures.
    """
    x = as_postures(postures, min_rows=5)
    if not 0.0 < test_fraction < 1.0:
        raise ValueError(f"test_fraction: must be in (0, 1), got {test_fraction!r}")
    order = np.random.default_rng(seed).permutation(x.shape[0])
    n_test = max(1, round(test_fraction * x.shape[0]))
    test, train = x[order[:n_test]], x[order[n_test:]]
    rows = []
    for m in dims:
        pca = fit_pca(train, m)
        pca_err = pca.decode(pca.encode(test)) - test
        net = fit_nonlinear(train, m, seed=seed)
        codes = net.project(test) if project else net.encode(test)
        net_err = net.evaluate_batch(codes) - test
        rows.append(
            ComparisonRow(int(m), float(np.sqrt(np.mean(pca_err**2))), float(np.sqrt(np.mean(net_err**2))))
        )
    return tuple(rows)


def roc_benchmark(
    tables: Mapping[str, RocTable] | Sequence[RocTable], n_per_table: int = 60, *, seed: int = 0
) -> tuple[tuple[VarianceRow, ...], tuple[ComparisonRow, ...]]:
    """PCA variance table (M = 1..6) and held-out PCA-vs-nonlinear RMSE (M = 2, 3) on ROC postures.

    Postures come from :func:`sample_roc_postures` with ``default_rng(seed)``; RMSE in radians.
    """
    postures = sample_roc_postures(tables, n_per_table, np.random.default_rng(seed))
    return pca_variance_table(postures, 6), compare_pca_nonlinear(postures, (2, 3), seed=seed)
