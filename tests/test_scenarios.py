"""Scenarios, metrics and the paper's claims that hold at the project's defaults.

Claims are checked on several seeds with margins derived from the trial-to-trial spread seen
in ``sshc reproduce``; the closing numbers come from the full reproduction, not from here.
"""

from __future__ import annotations

import numpy as np
import pytest

from sshc.plants.kinematic import paper_hand
from sshc.scenarios import paper
from sshc.scenarios.pushes import manifold_normal, retained_metrics
from sshc.scenarios.reproduce import (
    FRONTIER_REST_THRESHOLDS,
    ReproduceConfig,
    make_controllers,
    oracle_release,
    pareto_front,
    run_frontier,
    run_scenarios,
)
from sshc.scenarios.simulate import simulate
from sshc.scenarios.trials import run_paired_push_trials, summarise, worst_of
from sshc.synergy.linear import paper_synergy


@pytest.fixture(scope="module")
def metrics() -> dict:
    return run_scenarios(ReproduceConfig(trials=3, seed=1))


def test_metrics_have_the_documented_shape(metrics: dict) -> None:
    assert set(metrics) == {"fig5", "release", "along", "off", "hold_noise", "free"}
    for scenario, per_controller in metrics.items():
        extra = {"contact_oracle", "bayes_observer"} if scenario == "release" else set()
        assert set(per_controller) == {"sshc", "sshc_adaptive", "integrator", "inverse_feedback"} | extra
    fig5 = metrics["fig5"]["sshc"]
    for key in (
        "pinch_middle",
        "pinch_index",
        "pinch_thumb",
        "full_middle",
        "full_index",
        "full_thumb",
        "hold_mismatch",
        "full_middle_mismatch",
        "reopen_error",
    ):
        assert np.isfinite(fig5[key]) and f"{key}_sd" in fig5
    assert {f"latency_s_T{t:g}" for t in paper.RELEASE_HOLD_TIMES} <= set(metrics["release"]["sshc"])
    assert {f"off_object_T{t:g}" for t in paper.RELEASE_HOLD_TIMES} <= set(metrics["release"]["sshc"])


def test_sshc_grasps_the_slot_object(metrics: dict) -> None:
    m = metrics["fig5"]["sshc"]
    assert abs(m["pinch_index"] - 0.1) <= 0.05 and abs(m["pinch_thumb"] + 0.1) <= 0.05
    assert abs(m["full_index"] - 0.1) <= 0.05 and abs(m["full_thumb"] + 0.1) <= 0.05
    assert abs(m["full_middle"] - 0.6) <= 0.05
    assert m["pinch_middle"] >= 0.7  # kept away from its 0.6 limit in the pinch
    assert m["reopen_error"] <= 0.05


def test_sshc_forms_to_the_object(metrics: dict) -> None:
    assert (
        metrics["fig5"]["sshc"]["full_middle_mismatch"]
        <= 0.5 * metrics["fig5"]["integrator"]["full_middle_mismatch"]
    )


def test_sshc_rejects_pushes_off_the_manifold(metrics: dict) -> None:
    assert abs(metrics["off"]["sshc"]["residual_fraction"]) <= 0.1


def test_integrator_has_no_compliance(metrics: dict) -> None:
    assert abs(metrics["along"]["integrator"]["retained_fraction"]) <= 0.1


def test_sshc_is_compliant_along_the_manifold_without_noise(metrics: dict) -> None:
    # Noise-free the push response is deterministic: the displacement test at rest measures no
    # noise, finds the push at once and restarts the estimate on it (asked: >= 0.85).
    for name in ("sshc", "sshc_adaptive"):
        assert metrics["along"][name]["retained_fraction_noise_free"] == pytest.approx(1.0, abs=0.01)


def test_noise_free_along_push_is_retained_and_off_push_rejected_exactly() -> None:
    config = ReproduceConfig(trials=1)
    g = paper_synergy()
    ctl = make_controllers(config)["sshc"]
    quiet = paper_hand(noise_sd=0.0)
    normal = manifold_normal(g, paper.HALF_CLOSED)
    np.testing.assert_allclose(normal, np.array([0.0, 1.0, 1.0]) / np.sqrt(2.0), atol=1e-12)
    off = retained_metrics(simulate(ctl, quiet, paper.off(g), 0), paper.off(g), normal)
    assert abs(off["fraction"]) < 1e-9
    along = paper.along()
    direction = paper.push_direction_along()
    kept = retained_metrics(simulate(ctl, quiet, along, 0), along, direction)["fraction"]
    paired = run_paired_push_trials(ctl, quiet, along, direction, [[0]])[0]["fraction"]
    assert kept == pytest.approx(1.0, abs=0.01)  # the push restart keeps the whole push
    assert paired == pytest.approx(kept, abs=1e-12)  # without noise the reference run is still


def test_paired_push_measurement_cancels_shared_noise() -> None:
    """With a fixed-Q SSHC and no constraint met the loop is linear, so the pushed and the
    reference run differ only by the push's own response, except that a held finger does not
    follow the noise-driven wander of its servo during the hold. That residue is of the order of
    the finger's 1 s wander in the reference run, about 0.01 at sd 0.05: allow 0.05."""
    config = ReproduceConfig(trials=1, noise_sd=0.05)
    ctl = make_controllers(config)["sshc"]
    along, direction = paper.along(), paper.push_direction_along()
    noisy = run_paired_push_trials(ctl, paper_hand(noise_sd=0.05), along, direction, [[1], [2]])
    clean = run_paired_push_trials(ctl, paper_hand(noise_sd=0.0), along, direction, [[1]])
    for row in noisy:
        assert row["fraction"] == pytest.approx(clean[0]["fraction"], abs=0.05)


def test_same_seed_same_run_bit_for_bit() -> None:
    config = ReproduceConfig(trials=1)
    ctl = make_controllers(config)["sshc"]
    a = simulate(ctl, paper_hand(), paper.fig5(), 42)
    b = simulate(ctl, paper_hand(), paper.fig5(), 42)
    c = simulate(ctl, paper_hand(), paper.fig5(), 43)
    for x, y in zip(a, b, strict=True):
        np.testing.assert_array_equal(x, y)
    assert not np.array_equal(a.actual, c.actual)


def test_frontier_sweeps_each_controllers_compliance_knob() -> None:
    # The default SSHC (the rest model) over its push test's threshold: at rest Q_p moves nothing,
    # so the hold's drift is the same at every threshold and a lower one keeps more of the push.
    frontier = run_frontier(ReproduceConfig(trials=2))
    rest = frontier["sshc"]
    assert rest["threshold"] == list(FRONTIER_REST_THRESHOLDS)
    assert len(set(rest["drift_rms"])) == 1
    assert rest["retained_fraction"][0] > rest["retained_fraction"][-1]
    assert len(frontier["inverse_feedback"]["drift_rms"]) == len(frontier["inverse_feedback"]["cutoff_hz"])
    assert isinstance(frontier["comparison"]["sshc_dominates"], bool)
    # With the displacement test at rest instead: more position process noise, more drift.
    pushed = run_frontier(ReproduceConfig(trials=1, push_restart=True, rest_hold=False))["sshc"]
    assert len(pushed["drift_rms"]) == len(pushed["q_p_scale"])
    assert pushed["drift_rms"][-1] > pushed["drift_rms"][0]


def test_pareto_front_drops_beaten_settings() -> None:
    points = [(0.2, 0.03), (0.5, 0.09), (0.4, 0.2), (0.8, 0.15), (0.1, 0.05), (0.8, 0.3)]
    # (0.4, 0.2) is beaten by (0.5, 0.09) and (0.8, 0.15); (0.1, 0.05) by (0.2, 0.03).
    assert pareto_front(points) == [(0.2, 0.03), (0.5, 0.09), (0.8, 0.15)]


def test_contact_oracle_bounds_the_release_latency() -> None:
    release = oracle_release(ReproduceConfig(trials=1))
    # It reverses from exactly the contact: the servo's 3-sample group delay plus the 0.1 of p1
    # the command must travel at 0.5 /s to reach 0.05 off the object, give or take a sample.
    for hold in paper.RELEASE_HOLD_TIMES:
        assert release[f"latency_s_T{hold:g}"] == pytest.approx(0.14, abs=0.021)


@pytest.mark.parametrize(("field", "value"), [("trials", 0), ("noise_sd", -1.0), ("transition", "x")])
def test_bad_config_is_refused(field: str, value: object) -> None:
    with pytest.raises(ValueError, match=field):
        ReproduceConfig(**{field: value})  # type: ignore[arg-type]


def test_worst_latency_is_nan_when_a_trial_never_released() -> None:
    released = summarise([{"a": 0.2, "b": 0.3}, {"a": 0.4, "b": 0.3}])
    assert worst_of(released, ["a", "b"]) == pytest.approx(0.3)
    one_never = summarise([{"a": 0.2, "b": float("nan")}, {"a": 0.4, "b": 0.1}])
    assert one_never["b"] == pytest.approx(0.1) and one_never["b_missing"] == 1.0
    assert np.isnan(worst_of(one_never, ["a", "b"]))  # not the 0.3 of the trials that did release
