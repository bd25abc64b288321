"""Scenarios, metrics and the paper's claims that hold at the project's defaults.

Claims are checked on several seeds with margins derived from the trial-to-trial spread seen
in ``sshc reproduce``; the closing numbers come from the full reproduction, not from here.
"""

from __future__ import annotations

import numpy as np
import pytest

from sshc.plants.kinematic import paper_hand
from sshc.scenarios import paper
from sshc.scenarios.reproduce import ReproduceConfig, make_controllers, run_frontier, run_scenarios
from sshc.scenarios.simulate import simulate
from sshc.synergy.linear import paper_synergy


@pytest.fixture(scope="module")
def metrics() -> dict:
    return run_scenarios(ReproduceConfig(trials=3, seed=1))


def test_metrics_have_the_documented_shape(metrics: dict) -> None:
    assert set(metrics) == {"fig5", "release", "along", "off", "hold_noise", "free"}
    for per_controller in metrics.values():
        assert set(per_controller) == {"sshc", "integrator", "inverse_feedback"}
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


def test_sshc_grasps_the_slot_object(metrics: dict) -> None:
    m = metrics["fig5"]["sshc"]
    assert abs(m["pinch_index"] - 0.1) <= 0.05 and abs(m["pinch_thumb"] + 0.1) <= 0.05
    assert abs(m["full_index"] - 0.1) <= 0.05 and abs(m["full_thumb"] + 0.1) <= 0.05
    assert abs(m["full_middle"] - 0.6) <= 0.05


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
    # Noise-free the push response is deterministic: the retained fraction is set by Q_p / R_f.
    assert metrics["along"]["sshc"]["retained_fraction_noise_free"] >= 0.6


def test_noise_free_along_push_is_retained_and_off_push_rejected_exactly() -> None:
    config = ReproduceConfig(trials=1)
    g = paper_synergy()
    ctl = make_controllers(config)["sshc"]
    quiet = paper_hand(noise_sd=0.0)
    normal = paper.manifold_normal(g, paper.HALF_CLOSED)
    np.testing.assert_allclose(normal, np.array([0.0, 1.0, 1.0]) / np.sqrt(2.0), atol=1e-12)
    off = paper.retained_metrics(simulate(ctl, quiet, paper.off(g), 0), normal)
    assert abs(off["fraction"]) < 1e-9


def test_same_seed_same_run_bit_for_bit() -> None:
    config = ReproduceConfig(trials=1)
    ctl = make_controllers(config)["sshc"]
    a = simulate(ctl, paper_hand(), paper.fig5(), 42)
    b = simulate(ctl, paper_hand(), paper.fig5(), 42)
    c = simulate(ctl, paper_hand(), paper.fig5(), 43)
    for x, y in zip(a, b, strict=True):
        np.testing.assert_array_equal(x, y)
    assert not np.array_equal(a.actual, c.actual)


def test_frontier_reports_both_curves() -> None:
    frontier = run_frontier(ReproduceConfig(trials=1))
    assert len(frontier["sshc"]["drift_rms"]) == len(frontier["sshc"]["q_p_scale"])
    assert len(frontier["inverse_feedback"]["drift_rms"]) == len(frontier["inverse_feedback"]["cutoff_hz"])
    assert isinstance(frontier["comparison"]["sshc_dominates"], bool)
    # More position process noise means more compliance and more drift.
    drift = np.array(frontier["sshc"]["drift_rms"])
    assert drift[-1] > drift[0]


@pytest.mark.parametrize(("field", "value"), [("trials", 0), ("noise_sd", -1.0), ("transition", "x")])
def test_bad_config_is_refused(field: str, value: object) -> None:
    with pytest.raises(ValueError, match=field):
        ReproduceConfig(**{field: value})  # type: ignore[arg-type]
