"""Held-out comparison of PCA and the learned map on ROC postures: a random split and whole grasps.

Postures interpolated densely along the same ROC tables are close neighbours of each other: on a
random split nearly every test posture lies between two training postures of the same grasp, so
the random split measures interpolation within known grasps. :func:`leave_one_table_out` holds out
whole grasps instead: for each table in turn, both models are fitted on the postures of every other
table and tested on that table's postures, the question a new grasp asks.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any, NamedTuple

import numpy as np

from sshc.synergy.fit import ComparisonRow, compare_pca_nonlinear, fit_nonlinear, fit_pca, sample_roc_postures
from sshc.synergy.roc import RocTable

__all__ = ["SplitRow", "leave_one_table_out", "roc_split_benchmark"]


class SplitRow(NamedTuple):
    """Held-out RMSE (radians, over joints and test postures) of both models under one split."""

    split: str
    n_dims: int
    pca_rmse: float
    nonlinear_rmse: float


def _tables(tables: Mapping[str, RocTable] | Sequence[RocTable]) -> list[RocTable]:
    items = list(tables.values()) if isinstance(tables, Mapping) else list(tables)
    if len(items) < 2:
        raise ValueError("leave_one_table_out: needs at least 2 tables")
    return items


def leave_one_table_out(
    tables: Mapping[str, RocTable] | Sequence[RocTable],
    n_per_table: int = 60,
    dims: Sequence[int] = (2, 3),
    *,
    seed: int = 0,
    project: bool = True,
    nonlinear: bool = True,
    fit_options: Mapping[str, Any] | None = None,
) -> tuple[ComparisonRow, ...]:
    """Held-out RMSE of PCA and :func:`~sshc.synergy.fit.fit_nonlinear` with whole tables held out.

    Postures are sampled as in :func:`~sshc.synergy.fit.sample_roc_postures` (``n_per_table`` per
    table, ``default_rng(seed)``). For each table k, both models are fitted on the other tables'
    postures and code table k's postures (PCA by projection; the learned map by
    :meth:`~sshc.synergy.fit.AutoencoderSynergy.project`, or its encoder if ``project`` is false).
    The RMSE pools every fold's errors. ``nonlinear=False`` skips the learned map (NaN there);
    ``fit_options`` go to ``fit_nonlinear`` (e.g. ``hidden``, ``max_iter``).

    Returns
    -------
    tuple of ComparisonRow
        One row per M in ``dims``.
    """
    items = _tables(tables)
    postures = sample_roc_postures(items, n_per_table, np.random.default_rng(seed))
    owner = np.repeat(np.arange(len(items)), n_per_table)
    options = dict(fit_options or {})
    rows = []
    for m in dims:
        pca_sq, net_sq, count = 0.0, 0.0, 0
        for k in range(len(items)):
            train, test = postures[owner != k], postures[owner == k]
            pca = fit_pca(train, m)
            pca_sq += float(np.sum((pca.decode(pca.encode(test)) - test) ** 2))
            if nonlinear:
                net = fit_nonlinear(train, m, seed=seed, **options)
                codes = net.project(test) if project else net.encode(test)
                net_sq += float(np.sum((net.evaluate_batch(codes) - test) ** 2))
            count += test.size
        net_rmse = float(np.sqrt(net_sq / count)) if nonlinear else float("nan")
        rows.append(ComparisonRow(int(m), float(np.sqrt(pca_sq / count)), net_rmse))
    return tuple(rows)


def roc_split_benchmark(
    tables: Mapping[str, RocTable] | Sequence[RocTable],
    n_per_table: int = 60,
    dims: Sequence[int] = (2, 3),
    *,
    seed: int = 0,
) -> tuple[SplitRow, ...]:
    """Both splits side by side: ``"random"`` (80/20 of all postures, as
    :func:`~sshc.synergy.fit.roc_benchmark`) and ``"leave-one-table-out"``."""
    postures = sample_roc_postures(_tables(tables), n_per_table, np.random.default_rng(seed))
    random_rows = compare_pca_nonlinear(postures, dims, seed=seed)
    held_rows = leave_one_table_out(tables, n_per_table, dims, seed=seed)
    return tuple(SplitRow("random", *r) for r in random_rows) + tuple(
        SplitRow("leave-one-table-out", *r) for r in held_rows
    )
