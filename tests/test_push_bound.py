"""The push-detection bound, the Bayes detector, the SSHC's push test measured on it, and tails."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import stats

from sshc.controllers.sshc import SSHController
from sshc.estimation.defaults import default_params
from sshc.plotting.bounds import bound_frontier_figure, roc_figure, tails_figure
from sshc.plotting.style import MIN_FONT_PT, min_font_size
from sshc.scenarios import paper
from sshc.scenarios.push_bound import (
    at_false_alarm_rate,
    bayes_push_observer,
    detection_bound,
    known_onset_detection,
    push_snr,
)
from sshc.scenarios.push_roc import (
    along_detections,
    rest_false_alarms,
    with_push_restart,
    with_rest_model,
    with_threshold,
)
from sshc.scenarios.reproduce import ReproduceConfig, make_controllers
from sshc.scenarios.tails import empirical_quantile, tail_stats
from sshc.synergy.linear import paper_synergy

NOISE_SD = math.sqrt(0.3)
# A binomial estimate of p from n trials is within Z sd of p except with probability ~1e-6.
Z = 5.0


def _binomial_tolerance(p: float, n: int) -> float:
    return Z * math.sqrt(max(p * (1.0 - p), 1.0 / n) / n)


def _along_snr() -> float:
    return push_snr(
        paper_synergy(), paper.push_direction_along(), paper.PUSH_SIZE, NOISE_SD, paper.HALF_CLOSED
    )


def test_the_along_push_carries_its_known_evidence_and_an_off_push_none() -> None:
    # Inside the manifold the whole push is seen: snr = size / sigma, 7.5 nats over its 50 samples.
    snr = _along_snr()
    assert snr == pytest.approx(paper.PUSH_SIZE / NOISE_SD, rel=1e-12)
    assert 0.5 * snr**2 * 50 == pytest.approx(7.5, rel=1e-12)
    normal = np.array([0.0, 1.0, 1.0]) / math.sqrt(2.0)  # the manifold's normal: invisible on it
    assert push_snr(paper_synergy(), normal, 0.3, NOISE_SD, paper.HALF_CLOSED) == pytest.approx(
        0.0, abs=1e-12
    )


@pytest.mark.parametrize("alpha", [0.01, 0.1])
def test_the_analytic_detection_matches_a_monte_carlo_of_the_same_test(alpha: float) -> None:
    # The Neyman-Pearson test at a known onset: the sum of n samples of N(snr, 1) against its
    # level-alpha threshold under N(0, 1).
    snr, n, trials = _along_snr(), 50, 20000
    rng = np.random.default_rng(11)
    threshold = stats.norm.ppf(1.0 - alpha) * math.sqrt(n)
    hits = (rng.standard_normal((trials, n)) + snr).sum(axis=1) > threshold
    quiet = rng.standard_normal((trials, n)).sum(axis=1) > threshold
    power = float(known_onset_detection(snr * math.sqrt(n), alpha))
    assert abs(hits.mean() - power) <= _binomial_tolerance(power, trials)
    assert abs(quiet.mean() - alpha) <= _binomial_tolerance(alpha, trials)


def test_the_bound_is_the_known_onset_test_at_the_windows_false_alarm_probability() -> None:
    snr, n = _along_snr(), 50
    rates = np.array([0.0, 0.1, 1.0, 7.0, 1e6])
    alpha = np.minimum(rates * n * 0.02 / 60.0, 1.0)
    bound = detection_bound(snr, n, rates)
    np.testing.assert_allclose(bound, known_onset_detection(snr * math.sqrt(n), alpha), rtol=0, atol=0)
    assert bound[0] == 0.0 and bound[-1] == 1.0
    assert np.all(np.diff(bound) >= 0.0)
    with pytest.raises(ValueError, match="false_alarms_per_minute"):
        detection_bound(snr, n, -1.0)


def test_the_bayes_detector_stays_under_the_bound_and_is_deterministic() -> None:
    snr, runs, minutes = _along_snr(), 400, 40
    thresholds = [5.0, 8.0]
    rest = bayes_push_observer(snr, thresholds, trials=minutes, n_steps=3000, push=None, seed=3)
    pushes = bayes_push_observer(snr, thresholds, trials=runs, n_steps=200, push=(50, 100), seed=4)
    again = bayes_push_observer(snr, thresholds, trials=runs, n_steps=200, push=(50, 100), seed=4)
    for a, b in zip(pushes, again, strict=True):
        np.testing.assert_array_equal(a, b)
    for i in range(len(thresholds)):
        count = int(rest.false_alarms[i].sum())
        # The rate's upper 1e-6 Poisson limit: the bound there can only be higher.
        upper = stats.chi2.ppf(1.0 - 1e-6, 2 * (count + 1)) / 2.0 / minutes
        detected = float(pushes.detected[i].mean())
        assert detected - _binomial_tolerance(detected, runs) <= detection_bound(snr, 50, upper)
    # A lower threshold detects more and alarms more.
    assert pushes.detected[0].mean() > pushes.detected[1].mean()
    assert rest.false_alarms[0].sum() > rest.false_alarms[1].sum()


def test_the_bayes_detector_keeps_a_push_it_detects_and_never_moves_with_a_high_threshold() -> None:
    snr = _along_snr()
    runs = bayes_push_observer(
        snr, [5.0, 1e9], trials=400, n_steps=200, push=(50, 100), seed=5, retain_window=(145, 155)
    )
    kept = runs.retained[0][runs.detected[0]]
    # Once detected, the estimate is the mean of >= 50 samples of sd 1 around snr: within 5 sd.
    assert abs(kept.mean() - 1.0) <= Z / (snr * math.sqrt(50 * kept.size)) + 0.15
    np.testing.assert_array_equal(runs.retained[1], 0.0)
    np.testing.assert_array_equal(runs.drift_rms[1], 0.0)


def test_the_sshcs_push_test_is_dominated_by_the_bound() -> None:
    config = ReproduceConfig()
    controller = make_controllers(config)["sshc"]
    assert isinstance(controller, SSHController)
    minutes, trials = 5.0, 15
    counts = rest_false_alarms(controller, config.noise_sd, trials=trials, seed=1, duration_s=20.0)
    along = along_detections(controller, config.noise_sd, trials=trials, seed=1)
    upper = stats.chi2.ppf(1.0 - 1e-6, 2 * (int(counts.sum()) + 1)) / 2.0 / minutes
    hits = int(along.detected.sum())
    lower = stats.beta.ppf(1e-6, hits, trials - hits + 1) if hits else 0.0  # Clopper-Pearson
    assert lower <= detection_bound(_along_snr(), 50, upper)
    assert along.retained.shape == (trials,) and np.all(np.isfinite(along.retained))
    # The same seeds, the same runs.
    again = along_detections(controller, config.noise_sd, trials=4, seed=1)
    np.testing.assert_array_equal(along.retained[:4], again.retained)
    np.testing.assert_array_equal(along.detected[:4], again.detected)


@pytest.mark.parametrize("test", ["rest_hold", "push_restart"])
def test_with_threshold_changes_only_the_push_tests_threshold(test: str) -> None:
    controller = make_controllers(ReproduceConfig())["sshc"]
    assert isinstance(controller, SSHController)
    if test == "push_restart":
        controller = with_push_restart(controller)
    changed = with_threshold(controller, 20.0)
    assert changed.feature_names == controller.feature_names
    pushes = [f for f in changed.features if f.name == test]
    assert pushes and all(f.threshold == 20.0 for f in pushes)  # type: ignore[attr-defined]
    plain = SSHController(default_params(paper_synergy(), feedback_variance=0.3), features=())
    with pytest.raises(ValueError, match="no push test"):
        with_threshold(plain, 20.0)
    with pytest.raises(ValueError, match="reports no 'push_restarts'"):
        rest_false_alarms(plain, NOISE_SD, trials=1, seed=0, duration_s=1.0)


def test_the_rest_model_takes_the_place_of_the_push_test_and_its_threshold_sweeps() -> None:
    controller = make_controllers(ReproduceConfig())["sshc"]
    assert isinstance(controller, SSHController)
    rest = with_rest_model(controller)
    assert "rest_hold" in rest.feature_names and "push_restart" not in rest.feature_names
    assert rest.params == controller.params
    swept = with_threshold(rest, 9.0)
    held = [f for f in swept.features if f.name == "rest_hold"]
    assert held and all(f.threshold == 9.0 for f in held)  # type: ignore[attr-defined]
    # Its restarts are the event the bound counts; at sd 0.05 (and R_f saying so) every along push
    # stands 6 sd out per sample: found at once and kept.
    precise = make_controllers(ReproduceConfig(noise_sd=0.05))["sshc"]
    assert isinstance(precise, SSHController)
    along = along_detections(with_rest_model(precise), 0.05, trials=3, seed=2)
    assert along.detected.all()
    np.testing.assert_allclose(along.retained, 1.0, atol=0.1)


def test_tails_of_hand_made_distributions() -> None:
    values = np.arange(1.0, 101.0)  # 1..100
    t = tail_stats(values)
    assert (t["trials"], t["never"], t["p50"], t["p95"], t["worst"]) == (100.0, 0.0, 50.0, 95.0, 100.0)
    assert t["mean"] == pytest.approx(50.5, rel=1e-12)
    low = tail_stats(values, "low")
    assert (low["p05"], low["worst"], low["p50"]) == (6.0, 1.0, 50.0)
    # Never-released trials count as later than every other.
    some = values.copy()
    some[[3, 50, 70]] = np.nan
    t = tail_stats(some)
    assert t["never"] == 3.0 and math.isnan(t["worst"]) and t["p95"] == 98.0
    assert t["mean"] == pytest.approx(np.nanmean(some), rel=1e-12)
    many = values.copy()
    many[:6] = np.nan  # 6 of 100 never: the 95th is a "never"
    assert math.isnan(tail_stats(many)["p95"])
    assert empirical_quantile([0.2], 0.95) == 0.2
    assert math.isnan(tail_stats(many, "low")["worst"])
    with pytest.raises(ValueError, match="values"):
        tail_stats([])
    with pytest.raises(ValueError, match="worse"):
        tail_stats(values, "middle")  # type: ignore[arg-type]


def test_reading_a_curve_at_a_false_alarm_rate() -> None:
    rates, values = [0.01, 0.1, 1.0, 10.0], [0.1, 0.4, 0.7, 0.9]
    assert at_false_alarm_rate(rates, values, 0.1) == pytest.approx(0.4)
    assert at_false_alarm_rate(rates, values, math.sqrt(0.1)) == pytest.approx(0.55)  # halfway in log
    assert math.isnan(at_false_alarm_rate(rates, values, 20.0))
    assert math.isnan(at_false_alarm_rate(rates, values, 0.0))


def test_the_bound_figures_keep_the_print_font_size() -> None:
    rates = [0.01, 0.1, 1.0]
    point = {
        "false_alarms_per_min": 1.0,
        "detection": 0.5,
        "threshold": 12.0,
        "retained_fraction": 0.6,
    }
    bayes = {
        "false_alarms_per_min": rates,
        "detection": [0.3, 0.6, 0.9],
        "d_prime": 3.87,
        "retained_fraction": [0.3, 0.6, 0.9],
        "drift_rms": [0.0, 0.001, 0.01],
    }
    roc = {
        "bound": {"false_alarms_per_min": rates, "detection": [0.5, 0.8, 0.95]},
        "bayes": bayes,
        "bayes_bank": bayes,
        "sshc": point,
        "sshc_sweep": [point],
    }
    curve = {
        "q_p_scale": [1.0, 2.0],
        "retained_fraction": [0.5, 0.7],
        "drift_rms": [0.1, 0.2],
        "retained_fraction_range": [[0.4, 0.6], [0.6, 0.8]],
        "drift_rms_range": [[0.1, 0.2], [0.1, 0.2]],
    }
    rest = {k: v for k, v in curve.items() if k != "q_p_scale"} | {"threshold": [9.0, 12.0]}
    frontier = {
        "sshc": curve,
        "sshc_rest": rest,
        "paper_filter": curve,
        "bayes": bayes,
        "bayes_bank": bayes,
        "config": {"seeds": [0, 1, 2]},
    }
    release = {"T0.5": {"latency_s": [0.1, 0.2, None], "p95": None, "never": 1.0}}
    tails = {
        "release": {"sshc": release},
        "along": {"sshc": {"retained_fraction": [0.2, 0.9, 1.0], "mean": 0.7, "p05": 0.2}},
    }
    for fig in (roc_figure(roc), bound_frontier_figure(frontier), tails_figure(tails)):
        assert min_font_size(fig) >= MIN_FONT_PT
