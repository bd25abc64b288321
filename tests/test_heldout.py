"""Held-out comparison with whole ROC tables left out, on a small case where the answer is known."""

from __future__ import annotations

import numpy as np
import pytest

from sshc.synergy.fit import compare_pca_nonlinear, fit_pca, sample_roc_postures
from sshc.synergy.heldout import leave_one_table_out
from sshc.synergy.mpl import MPL_HAND_JOINT_IDS
from sshc.synergy.roc import RocTable


def _tables() -> list[RocTable]:
    """Three grasps, each moving its own joint (amplitudes 1, 0.8, 0.6 rad)."""
    out = []
    for k, amplitude in enumerate((1.0, 0.8, 0.6)):
        closed = np.zeros(20)
        closed[k] = amplitude
        out.append(
            RocTable(
                k + 1, f"g{k}", MPL_HAND_JOINT_IDS, np.array([0.0, 1.0]), np.stack([np.zeros(20), closed])
            )
        )
    return out


def test_pca_with_a_table_held_out_is_the_manual_fold_loop() -> None:
    tables = _tables()
    (row,) = leave_one_table_out(tables, 20, (2,), seed=4, nonlinear=False)
    postures = sample_roc_postures(tables, 20, np.random.default_rng(4))
    sq = 0.0
    for k in range(3):
        keep = np.repeat(np.arange(3), 20) != k
        fit = fit_pca(postures[keep], 2)
        sq += float(np.sum((fit.decode(fit.encode(postures[~keep])) - postures[~keep]) ** 2))
    assert row.pca_rmse == pytest.approx(np.sqrt(sq / postures.size))
    assert np.isnan(row.nonlinear_rmse)


def test_holding_out_a_grasp_is_harder_than_a_random_split() -> None:
    tables = _tables()
    postures = sample_roc_postures(tables, 20, np.random.default_rng(0))
    (random_row,) = compare_pca_nonlinear(postures, (2,), seed=0, project=False)
    options = {"hidden": 4, "max_iter": 20}
    (held,) = leave_one_table_out(tables, 20, (2,), seed=0, project=False, fit_options=options)
    # A grasp never seen moves a joint no training posture moves: two components cannot code it.
    assert held.pca_rmse > 2 * random_row.pca_rmse
    assert np.isfinite(held.nonlinear_rmse)
