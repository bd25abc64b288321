"""Learned synergy spaces: PCA on ROC postures and the nonlinear autoencoder map."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from sshc.synergy.base import Box
from sshc.synergy.eigengrasp import read_eigengrasps, write_eigengrasps
from sshc.synergy.fit import (
    AutoencoderSynergy,
    ComparisonRow,
    compare_pca_nonlinear,
    fit_nonlinear,
    fit_pca,
    pca_variance_table,
    sample_roc_postures,
)
from sshc.synergy.roc import RocSynergy, RocTable, read_roc_tables

DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data"

#: Measured nonlinear/PCA held-out RMSE ratios on 60 postures per table, split seeds 0-3: 0.25-0.31
#: (M=2) and 0.15-0.23 (M=3) with least-squares coordinates, 0.32-0.40 and 0.16-0.25 with the encoder
#: alone. The assertions keep a wide margin above those.
MAX_RMSE_RATIO = 0.5
MAX_RMSE_RATIO_ENCODER = 0.6


@pytest.fixture(scope="module")
def tables() -> dict[str, RocTable]:
    if not DATA.is_dir():
        pytest.skip(f"reference data not found at {DATA}")
    return read_roc_tables(DATA / "mpl_gen3_roc.xml")


@pytest.fixture(scope="module")
def postures(tables: dict[str, RocTable]) -> np.ndarray:
    return sample_roc_postures(tables, 60, np.random.default_rng(0))


@pytest.fixture(scope="module")
def comparison(postures: np.ndarray) -> tuple[ComparisonRow, ...]:
    return compare_pca_nonlinear(postures, (2, 3), seed=0)


def test_sampling_is_table_major_and_reproducible(tables: dict[str, RocTable]) -> None:
    a = sample_roc_postures(tables, 5, np.random.default_rng(7))
    b = sample_roc_postures(tables, 5, np.random.default_rng(7))
    assert a.shape == (17 * 5, 20) and a.dtype == np.float64
    assert np.array_equal(a, b)
    # Each block of rows lies on its table's curve: every row equals the table at some position.
    rng = np.random.default_rng(7)
    for k, table in enumerate(tables.values()):
        x = rng.uniform(0.0, 1.0, (5, 1))
        assert np.array_equal(a[5 * k : 5 * k + 5], RocSynergy(table).evaluate_batch(x))
    with pytest.raises(ValueError, match="n_per_table"):
        sample_roc_postures(tables, 0, rng)


def test_pca_variance_on_roc_postures(postures: np.ndarray) -> None:
    fit = fit_pca(postures, 6)
    centred = postures - postures.mean(axis=0)
    eig = np.linalg.eigvalsh(centred.T @ centred / (len(postures) - 1))[::-1]
    assert np.allclose(fit.explained_variance, eig[:6], rtol=1e-10)
    assert np.allclose(fit.explained_variance_ratio, eig[:6] / eig.sum(), rtol=1e-10)
    assert np.allclose(fit.components @ fit.components.T, np.eye(6), atol=1e-12)
    assert np.all(np.diff(fit.explained_variance_ratio) <= 0.0)
    table = pca_variance_table(postures, 6)
    assert [row.n_dims for row in table] == [1, 2, 3, 4, 5, 6]
    cumulative = np.array([row.cumulative for row in table])
    assert np.allclose(cumulative, np.cumsum(fit.explained_variance_ratio))
    # Seventeen distinct grasps: one component explains about 58%, six about 96%.
    assert 0.5 < cumulative[0] < 0.65 and 0.93 < cumulative[5] < 0.99
    assert cumulative[2] < 0.85  # three linear dimensions leave a fifth of the variance


def test_pca_codes_eigengrasps_and_synergy(postures: np.ndarray) -> None:
    fit = fit_pca(postures, 3)
    codes = fit.encode(postures)
    assert codes.shape == (len(postures), 3)
    assert np.allclose(codes.min(axis=0), fit.score_range[:, 0])
    eg = fit.to_eigengrasps()
    again = read_eigengrasps(write_eigengrasps(eg))
    assert np.array_equal(again.directions, fit.components) and np.array_equal(again.origin, fit.mean)
    assert np.array_equal(again.eigenvalues, fit.explained_variance)
    g = fit.to_synergy(Box(postures.min(axis=0), postures.max(axis=0)))
    assert np.allclose(g.evaluate_batch(codes), fit.decode(codes), atol=1e-14)
    with pytest.raises(ValueError, match="n_dims"):
        fit_pca(postures, 0)
    with pytest.raises(ValueError, match="postures"):
        fit_pca(postures[:, 0], 2)


def test_nonlinear_beats_pca_on_held_out_postures(comparison: tuple[ComparisonRow, ...]) -> None:
    assert [row.n_dims for row in comparison] == [2, 3]
    for row in comparison:
        assert row.nonlinear_rmse < MAX_RMSE_RATIO * row.pca_rmse, row


def test_nonlinear_beats_pca_with_the_encoder_alone(postures: np.ndarray) -> None:
    rows = compare_pca_nonlinear(postures, (2,), seed=1, project=False)
    assert rows[0].nonlinear_rmse < MAX_RMSE_RATIO_ENCODER * rows[0].pca_rmse, rows


@pytest.fixture(scope="module")
def learned(postures: np.ndarray) -> AutoencoderSynergy:
    # The Jacobian and interface checks need a trained map, not the best one: a shorter fit.
    return fit_nonlinear(postures[::2], 2, seed=0, max_iter=200)


def test_learned_map_jacobian_matches_finite_differences(learned: AutoencoderSynergy) -> None:
    box = learned.control_box
    rng = np.random.default_rng(5)
    points = np.vstack([rng.uniform(box.lower, box.upper, (10, 2)), box.lower, box.upper])
    for p in points:
        jac = learned.jacobian(p)
        assert jac.shape == (20, 2)
        h = 1e-6
        numeric = np.column_stack([(learned(p + h * e) - learned(p - h * e)) / (2 * h) for e in np.eye(2)])
        assert np.allclose(jac, numeric, rtol=1e-6, atol=1e-7)


def test_learned_map_interface_and_determinism(postures: np.ndarray, learned: AutoencoderSynergy) -> None:
    assert (learned.n_controls, learned.n_joints) == (2, 20)
    codes = learned.encode(postures[::2])  # the training postures span the control box
    assert np.allclose(codes.min(axis=0), learned.control_box.lower)
    assert np.allclose(codes.max(axis=0), learned.control_box.upper)
    batch = learned.evaluate_batch(codes[:7])
    assert np.allclose(batch, np.stack([learned(c) for c in codes[:7]]), atol=1e-14)
    small = [fit_nonlinear(postures[::5], 2, seed=s, max_iter=50) for s in (3, 3, 4)]
    outputs = [g.evaluate_batch(codes[:7]) for g in small]
    assert np.array_equal(outputs[0], outputs[1])
    assert not np.allclose(outputs[0], outputs[2])
    projected = learned.project(postures[1:10:2])
    assert projected.shape == (5, 2) and learned.control_box.contains(projected)
    box = learned.control_box
    held_out = learned.encode(postures[1:10:2])
    for code, refined, q in zip(held_out, projected, postures[1:10:2], strict=True):
        start = np.sum((learned(box.clip(code)) - q) ** 2)
        assert np.sum((learned(refined) - q) ** 2) <= start + 1e-12
