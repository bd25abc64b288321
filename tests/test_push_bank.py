"""The direction-unknown Bayes push detector: its geometry, the 1-D oracle, the bank's cost."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest
from scipy.linalg import solve_triangular

from sshc.cli.bound import format_bound, format_roc
from sshc.scenarios import paper
from sshc.scenarios.bound_study import _against_bound, bank_curve, bayes_curve
from sshc.scenarios.push_bank import bank_templates, bayes_bank_observer, whitened_push
from sshc.scenarios.push_bound import bayes_push_observer, push_snr
from sshc.synergy.base import Box
from sshc.synergy.linear import LinearSynergy, paper_synergy
from synthetic_maps import TanhSynergy

NOISE_SD = math.sqrt(0.3)
THRESHOLDS = (3.0, 6.0, 9.0, 12.0)


def _along() -> np.ndarray:
    g = paper_synergy()
    return whitened_push(g, paper.push_direction_along(), paper.PUSH_SIZE, NOISE_SD, paper.HALF_CLOSED)


def test_a_whitened_push_has_the_length_of_its_snr_on_any_map() -> None:
    rng = np.random.default_rng(3)
    maps: list[tuple[Any, np.ndarray]] = [
        (paper_synergy(), paper.HALF_CLOSED),
        (TanhSynergy(5, 3, seed=2), np.array([0.3, -0.2, 0.5])),
    ]
    for g, at in maps:
        bank = bank_templates(g, 0.3, NOISE_SD, at)
        n = g.n_joints
        for joint in range(n):
            e = np.eye(n)[joint]
            v = whitened_push(g, e, 0.3, NOISE_SD, at)
            assert np.linalg.norm(v) == pytest.approx(push_snr(g, e, 0.3, NOISE_SD, at), rel=1e-12)
            np.testing.assert_allclose(bank[joint], v, rtol=0, atol=1e-15)
            np.testing.assert_allclose(bank[n + joint], -v, rtol=0, atol=1e-15)
        d = rng.standard_normal(n)
        d /= np.linalg.norm(d)
        assert np.linalg.norm(whitened_push(g, d, 0.3, NOISE_SD, at)) == pytest.approx(
            push_snr(g, d, 0.3, NOISE_SD, at), rel=1e-12
        )


def test_the_retained_component_is_the_pushed_fingers_retained_displacement() -> None:
    # A whitened displacement x is the control displacement sigma L^-T x, the joints' J L^-T x sigma.
    g = paper_synergy()
    affine = g.affine()
    assert affine is not None
    jac = affine[1]
    chol = np.linalg.cholesky(jac.T @ jac)
    v = _along()
    assert np.linalg.norm(v) == pytest.approx(paper.PUSH_SIZE / NOISE_SD, rel=1e-12)  # inside the manifold
    for x in np.random.default_rng(5).standard_normal((20, 2)):
        joints = jac @ solve_triangular(chol.T, x, lower=False) * NOISE_SD
        assert float(x @ v) / float(v @ v) == pytest.approx(joints[0] / paper.PUSH_SIZE, rel=1e-12)
        assert np.linalg.norm(joints) == pytest.approx(NOISE_SD * np.linalg.norm(x), rel=1e-12)


@pytest.mark.parametrize(
    ("push", "window"), [((50, 100), (145, 155)), (None, None)], ids=["along push", "rest"]
)
def test_one_template_pair_in_one_dimension_is_the_direction_known_detector(
    push: tuple[int, int] | None, window: tuple[int, int] | None
) -> None:
    snr = float(np.linalg.norm(_along()))
    known = bayes_push_observer(
        snr, THRESHOLDS, trials=300, n_steps=200, push=push, seed=5, retain_window=window
    )
    bank = bayes_bank_observer(
        [[snr], [-snr]], [snr], THRESHOLDS, trials=300, n_steps=200, push=push, seed=5, retain_window=window
    )
    assert known.false_alarms.sum() > 0
    for name in known._fields:
        np.testing.assert_array_equal(getattr(bank, name), getattr(known, name), err_msg=name)


def test_more_templates_fire_first_and_more_often_on_the_same_noise() -> None:
    bank = bank_templates(paper_synergy(), paper.PUSH_SIZE, NOISE_SD, paper.HALF_CLOSED)
    v = _along()
    kwargs: dict[str, Any] = {"trials": 200, "n_steps": 500, "push": None, "seed": 9}
    pair = bayes_bank_observer(np.stack([v, -v]), v, (6.0, 9.0), **kwargs)
    full = bayes_bank_observer(bank, v, (6.0, 9.0), **kwargs)
    # Until its first alarm every run holds the start, so the bank's highest CUSUM is at least the
    # pair's: a run where the pair fires is one where the bank has fired.
    assert np.all(full.false_alarms[pair.false_alarms > 0] > 0)
    assert np.all(full.false_alarms.sum(axis=1) > pair.false_alarms.sum(axis=1))


def test_the_bank_is_deterministic_and_keeps_a_push_it_detects() -> None:
    bank = bank_templates(paper_synergy(), paper.PUSH_SIZE, NOISE_SD, paper.HALF_CLOSED)
    v = _along()
    kwargs: dict[str, Any] = {"trials": 200, "n_steps": 200, "push": (50, 100), "retain_window": (145, 155)}
    first = bayes_bank_observer(bank, v, (6.0, 40.0), seed=4, **kwargs)
    again = bayes_bank_observer(bank, v, (6.0, 40.0), seed=np.random.default_rng(4), **kwargs)
    # The paper's index pushed open is its thumb pushed closed: a template twice is one CUSUM.
    np.testing.assert_array_equal(bank[1], bank[5])
    once = bayes_bank_observer(bank[[0, 1, 2, 3, 4]], v, (6.0, 40.0), seed=4, **kwargs)
    for name in first._fields:
        np.testing.assert_array_equal(getattr(first, name), getattr(again, name), err_msg=name)
        np.testing.assert_array_equal(getattr(first, name), getattr(once, name), err_msg=name)
    # No alarm at 40 nats: the hand never moves. At 6, a detected push is mostly kept.
    assert not first.detected[1].any() and np.all(first.retained[1] == 0.0)
    found = first.detected[0]
    assert found.mean() > 0.5 and first.retained[0][found].mean() > 0.5


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"templates": [0.5, -0.5]}, "templates"),
        ({"templates": [[0.5, 0.0], [0.0, 0.0]]}, "templates"),
        ({"templates": [[np.nan, 0.0]]}, "templates"),
        ({"truth": [0.5]}, "truth"),
        ({"truth": [0.0, 0.0]}, "truth"),
        ({"thresholds": [3.0, -1.0]}, "thresholds"),
        ({"trials": 0}, "trials"),
        ({"push": (10, 300)}, "push"),
        ({"retain_window": (5, 5)}, "retain_window"),
    ],
)
def test_bad_arguments_are_named_in_one_line(kwargs: dict[str, Any], match: str) -> None:
    args: dict[str, Any] = {
        "templates": [[0.5, 0.0], [-0.5, 0.0]],
        "truth": [0.5, 0.0],
        "thresholds": [3.0],
        "trials": 2,
        "n_steps": 100,
        "push": (10, 20),
        "seed": 0,
    } | kwargs
    with pytest.raises(ValueError, match=match) as info:
        bayes_bank_observer(**args)
    assert "\n" not in str(info.value)


def test_a_map_whose_feedback_does_not_fix_the_posture_is_refused() -> None:
    flat = LinearSynergy(np.zeros(3), np.ones((3, 2)), Box.uniform(2, -1.0, 1.0), Box.uniform(3, -2.0, 2.0))
    with pytest.raises(ValueError, match="synergy"):
        bank_templates(flat, 0.3, NOISE_SD)
    with pytest.raises(ValueError, match="direction"):
        whitened_push(paper_synergy(), np.zeros(3), 0.3, NOISE_SD)
    with pytest.raises(ValueError, match="noise_sd"):
        bank_templates(paper_synergy(), 0.3, 0.0)


def test_the_bank_curve_is_reproducible_and_read_beside_the_direction_known_one() -> None:
    settings: dict[str, Any] = {"trials": 40, "rest_minutes": 1.0, "seed": 2, "thresholds": (4.0, 8.0)}
    bank = bank_curve(NOISE_SD, **settings)
    assert bank == bank_curve(NOISE_SD, **settings)
    assert bank["templates"] == 6 and len(bank["retained_fraction"]) == 2
    assert bank["snr_per_sample"] == pytest.approx(paper.PUSH_SIZE / NOISE_SD, rel=1e-12)
    known = bayes_curve(NOISE_SD, **settings)
    point = {"false_alarms_per_min": 1.0, "detection": 0.5, "retained_fraction": 0.4}
    curve = {"false_alarms_per_min": [0.1, 10.0], "detection": [0.2, 0.6], "retained_fraction": [0.4, 0.8]}
    other = curve | {"retained_fraction": [0.2, 0.4]}
    out = _against_bound(point, curve, known["snr_per_sample"], known["samples"], other)
    # Halfway in log(rate): 0.6 and 0.3; the ratios are the point's 0.4 over each.
    assert out["bayes_retained_fraction"] == pytest.approx(0.6) and out[
        "bank_retained_fraction"
    ] == pytest.approx(0.3)
    assert out["retained_ratio_to_bayes"] == pytest.approx(0.4 / 0.6)
    assert out["retained_ratio_to_bank"] == pytest.approx(0.4 / 0.3)
    line = format_bound({"sshc": out})
    assert "bank's 0.300 (ratio 1.33)" in line
    table = format_roc({"sshc": out, "sshc_sweep": [out | {"threshold": 9.0}]}).splitlines()
    assert len(table) == 3 and "bank ret" in table[0] and table[1].split()[-2:] == ["0.300", "1.33"]
