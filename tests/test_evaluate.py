"""The 20-joint scenarios: metric shapes and the measured claims that hold at the defaults.

Margins: the targets are the issue's (retained >= 0.6, residual <= 0.1, stopped-finger mismatch at
most half the integrator's, release latency <= 0.25 s); single-trial values measured at these
settings sit far from them (retained 0.86-1.16, residual below 0.01, mismatch ratio below 0.3), so
one trial per scenario decides them. Both SSHCs restart from their stall posteriors on reversal
and release in 0.14-0.18 s over 5 trials (trial sd at most 0.023 s), within 0.04 s of the contact
oracle (an integrator told where the object is: the plant's own share, 0.14-0.16 s); asserted
<= 0.25 s and within 0.06 s of the oracle, three trial sd of slack.
"""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from sshc.scenarios import hands
from sshc.scenarios.evaluate import CONTROLLERS, SCENARIOS, EvaluateConfig, run_evaluation
from sshc.scenarios.limits import limit_push
from sshc.scenarios.tasks import HandTask, load_task, parse_synergy_spec

DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data"
CONFIG = EvaluateConfig(seed=2, trials=1, release_hold_times=(0.5, 2.0), hold_duration=3.0)


def _task(spec: str) -> HandTask:
    if not DATA.is_dir():
        pytest.skip("shared data folder missing")
    name = "mpl_gen3_roc.xml" if spec.startswith("roc") else "graspit_human_eigen_cgdb.xml"
    return load_task(DATA / name, parse_synergy_spec(spec))


@pytest.fixture(scope="module", params=["roc:Power Grasp,Tip Grasp", "eigen:2"])
def evaluated(request: pytest.FixtureRequest) -> tuple[HandTask, dict]:
    task = _task(request.param)
    return task, run_evaluation(task, CONFIG)


def test_metrics_have_the_documented_shape(evaluated: tuple[HandTask, dict]) -> None:
    _, metrics = evaluated
    assert tuple(metrics) == SCENARIOS
    for scenario, per in metrics.items():
        extra = {"limits": {"sshc_raw_model", "sshc_unconstrained"}, "release": {"contact_oracle"}}
        assert set(per) == set(CONTROLLERS) | extra.get(scenario, set())
    sshc = {s: metrics[s]["sshc"] for s in SCENARIOS}
    for key in ("hold_mismatch", "stopped_mismatch", "free_mismatch", "contact_error", "free_closure"):
        assert key in sshc["grasp"] and f"{key}_sd" in sshc["grasp"]
    assert {"latency_s", "latency_s_T0.5", "latency_s_T2"} <= set(sshc["release"])
    assert {"joint_latency_s", "joint_latency_s_T0.5", "joint_latency_s_T2"} <= set(sshc["release"])
    assert "retained_fraction" in sshc["along"] and "residual_fraction" in sshc["off"]
    assert {"drift_rms", "jitter_rms"} <= set(sshc["hold_noise"])
    assert {"box_excess", "command_excess", "limit_latency_s", "reopen_error"} <= set(sshc["limits"])


def test_sshc_forms_to_the_object_that_stops_fingers_early(evaluated: tuple[HandTask, dict]) -> None:
    _, metrics = evaluated
    grasp = metrics["grasp"]
    assert grasp["sshc"]["stopped_mismatch"] <= 0.5 * grasp["integrator"]["stopped_mismatch"]
    assert grasp["sshc"]["contact_error"] < 0.01  # the stopped joints rest on the object


def test_pushes_along_are_kept_and_pushes_off_are_rejected(evaluated: tuple[HandTask, dict]) -> None:
    _, metrics = evaluated
    assert metrics["along"]["sshc"]["retained_fraction"] >= 0.6
    assert abs(metrics["along"]["integrator"]["retained_fraction"]) <= 0.1
    assert abs(metrics["off"]["sshc"]["residual_fraction"]) <= 0.1


def test_hold_under_noise_drifts_less_than_the_noise(evaluated: tuple[HandTask, dict]) -> None:
    _, metrics = evaluated
    # Feedback noise sd is 0.05 rad per joint; the hand's own RMS wander must stay well below it.
    assert metrics["hold_noise"]["sshc"]["drift_rms"] < 0.5 * CONFIG.noise_sd


def test_limits_never_wind_up_the_constrained_sshc(evaluated: tuple[HandTask, dict]) -> None:
    task, metrics = evaluated
    limits = metrics["limits"]
    assert limits["sshc"]["box_excess"] == 0.0 and limits["sshc"]["command_excess"] == 0.0
    assert limits["sshc"]["limited_joints"] >= 1  # the push really meets joint limits
    # Unconstrained, the unobserved coordinate integrates the command past the box edge.
    assert limits["sshc_unconstrained"]["box_excess"] > 0.5
    # Constrained, the hand is back open (to within the noise) once the command has reversed.
    assert limits["sshc"]["reopen_error"] < 2 * CONFIG.noise_sd
    assert limits["sshc_unconstrained"]["reopen_error"] > limits["sshc"]["reopen_error"]
    assert limit_push(task).n_steps > 0


def test_mpl_release_beats_the_integrator_and_the_raw_model_loses_the_open_hand(
    evaluated: tuple[HandTask, dict],
) -> None:
    task, metrics = evaluated
    if task.hand != "mpl":
        pytest.skip("measured on the MPL hand")
    assert metrics["release"]["sshc"]["latency_s"] < 0.5 * metrics["release"]["integrator"]["latency_s"]
    # With the raw ROC map as its model, joints held at their limits read as an object and the
    # estimate escapes into the Tip Grasp coordinate: the hand does not reopen.
    assert metrics["limits"]["sshc_raw_model"]["reopen_error"] > 0.3


def test_release_latency_is_bounded_below_by_the_contact_oracle(evaluated: tuple[HandTask, dict]) -> None:
    _, metrics = evaluated
    release = metrics["release"]
    oracle = release["contact_oracle"]["latency_s"]
    # Box-car fill (3-4 samples) plus 5 % of the path at half a path per second (5 samples): the
    # paper's 0.14 s, within a sample.
    assert 0.12 <= oracle <= 0.18
    for name in ("sshc", "sshc_adaptive"):
        assert release[name]["latency_s"] >= oracle - 0.02  # one sample of slack for the noise
    # The integrator winds up to the box edge; on the human hand it may not reopen at all within
    # the 1.5 s recorded (NaN), which is no sooner than the oracle either.
    integrator = release["integrator"]["latency_s"]
    assert np.isnan(integrator) or integrator >= oracle
    # The stall restart puts both SSHCs within a few samples of the oracle (measured 0.00-0.04 s).
    for name in ("sshc", "sshc_adaptive"):
        assert release[name]["latency_s"] <= min(0.25, oracle + 0.06)
    # The joint-mean measure waits for joints the path hardly moves at the contact: never sooner.
    assert release["contact_oracle"]["joint_latency_s"] >= oracle


def test_release_opening_is_zero_on_the_object_and_one_a_release_fraction_back() -> None:
    task = _task("roc:Power Grasp,Tip Grasp")
    g, lim = task.synergy, task.synergy.joint_limits
    postures = np.stack(
        [
            lim.clip(np.asarray(g(task.path(task.release_fraction - s))))
            for s in (0.0, 0.5 * hands.RELEASE_PATH_FRACTION, hands.RELEASE_PATH_FRACTION)
        ]
    )
    traj = SimpleNamespace(actual=postures)
    opening = hands.release_opening(traj, task)  # type: ignore[arg-type]
    assert opening[0] == 0.0 and opening[2] == pytest.approx(1.0, abs=1e-12)
    assert opening[1] == pytest.approx(0.5, abs=0.05)  # linear ROC: midway unless a waypoint lies between


def test_task_geometry() -> None:
    task = _task("roc:Cylindrical Grasp,Three Finger Pinch Grasp,Index")
    assert task.synergy.n_controls == 3 and task.hand == "mpl"
    contact = task.contact
    assert np.all(np.isfinite(contact[list(task.stopped_joints)]))
    assert np.isnan(np.delete(contact, task.stopped_joints)).all()
    normal = hands.interior_normal(task.synergy, task.hold_position)
    jac = task.synergy.jacobian(task.hold_position)
    tangent_room = jac * (normal != 0.0)[:, None]
    np.testing.assert_allclose(normal @ tangent_room, 0.0, atol=1e-9)
    assert np.linalg.norm(hands.along_direction(task)) == pytest.approx(1.0)
    six = _task("eigen:6")
    assert six.synergy.n_controls == 6
    assert six.synergy.control_box.contains(six.open_position)
    assert six.synergy.control_box.contains(six.closed_position)


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("pca:2", "expected"),
        ("roc:", "empty"),
        ("roc:A,A", "twice"),
        ("eigen:x", "whole"),
        ("eigen:0", ">= 1"),
    ],
)
def test_bad_synergy_specs(text: str, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        parse_synergy_spec(text)
