"""The rest model (sshc.features.rest) and the long sessions (sshc.scenarios.long_sessions)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from sshc._validate import FloatArray
from sshc.config import ControllerConfig, read_controller_config, write_controller_config
from sshc.controllers.sshc import BatchedSSHC, SSHController, default_features, feature_set
from sshc.estimation.defaults import default_params
from sshc.features.base import Feature
from sshc.features.rest import RestHold
from sshc.features.rest_cusum import cusum_start, cusum_step, push_directions
from sshc.features.sets import rest_features
from sshc.plants.batched import BatchedKinematicHand
from sshc.plants.kinematic import paper_hand
from sshc.scenarios import paper
from sshc.scenarios.long_sessions import (
    PushSpec,
    SessionRecord,
    push_metrics,
    push_session,
    random_push_starts,
    rest_session,
    run_session,
)
from sshc.scenarios.simulate import simulate
from sshc.scenarios.trials import run_paired_push_trials
from sshc.synergy.linear import paper_synergy

NOISE_SD = float(np.sqrt(0.3))


def _controller(*features: Feature, sd: float = NOISE_SD) -> SSHController:
    return SSHController(default_params(paper_synergy(), feedback_variance=sd**2), features=features)


def test_settings_are_checked_by_name() -> None:
    with pytest.raises(ValueError, match="settle"):
        RestHold(settle=0)
    with pytest.raises(ValueError, match="settle"):
        _controller(RestHold(settle=3))  # shorter than the command window of 5 samples
    with pytest.raises(ValueError, match="threshold"):
        RestHold(threshold=0.0)
    with pytest.raises(ValueError, match="size"):
        RestHold(size=float("nan"))
    with pytest.raises(ValueError, match="push_test"):
        RestHold(push_test=1)
    assert rest_features() == default_features()
    assert "rest_hold" in [f.name for f in default_features()]
    assert "push_restart" not in [f.name for f in default_features()]


@pytest.mark.parametrize("features", [(RestHold(push_test=False),), rest_features()])
def test_the_resting_estimate_is_held_exactly_without_push_evidence(features: tuple[Feature, ...]) -> None:
    # Zero command at the paper's noise: after `settle` samples the filter's update no longer moves
    # the position, and the velocity slots are zero, so the output is the same number every step.
    ctl = _controller(*features)
    traj = simulate(ctl, paper_hand(noise_sd=NOISE_SD), paper.hold_noise(), np.random.default_rng(4))
    settle = RestHold().settle_for(ctl.batch.plan)
    held = traj.position[settle:]
    assert np.array_equal(held, np.broadcast_to(held[0], held.shape))
    assert np.array_equal(
        traj.joint_command[settle:], np.broadcast_to(traj.joint_command[settle], (held.shape[0], 3))
    )
    assert ctl.summary().get("push_restarts", 0.0) == 0.0
    # The filter alone wanders on the same noise.
    alone = simulate(
        _controller(), paper_hand(noise_sd=NOISE_SD), paper.hold_noise(), np.random.default_rng(4)
    )
    assert np.ptp(alone.position[settle:], axis=0).max() > 0.01


def test_a_real_push_still_moves_the_resting_hand() -> None:
    # Feedback sd 0.05: the push of 0.3 stands out by 6 sd per sample (the middle finger alone,
    # one of the rest model's directions), so the CUSUM fires within a sample or two, and the
    # estimate then averages the feedback since the onset: after the push's 50 samples its error
    # has sd about 0.05 / sqrt(3 * 50) ~ 0.004 in p2 (0.013 of the push). The default's push
    # test restarts at the mean of at least 10 samples. Without a push test the rest model holds.
    along, direction = paper.along(), paper.push_direction_along()
    plant = paper_hand(noise_sd=0.05)
    for features in (default_features(), rest_features()):
        kept = run_paired_push_trials(_controller(*features, sd=0.05), plant, along, direction, [[1], [2]])
        for row in kept:
            assert row["fraction"] == pytest.approx(1.0, abs=0.2)
    rest = run_paired_push_trials(_controller(*rest_features(), sd=0.05), plant, along, direction, [[3]])
    assert rest[0]["fraction"] == pytest.approx(1.0, abs=0.05)
    held = run_paired_push_trials(
        _controller(RestHold(push_test=False), sd=0.05), plant, along, direction, [[1]]
    )
    assert abs(held[0]["fraction"]) < 0.05


def test_while_commanding_nothing_changes_bit_for_bit() -> None:
    # The release scenario never rests for more than `settle` samples: every output is the default's
    # without the rest model, bit for bit. Fig. 5 rests between its trials: identical up to there.
    plant = paper_hand(noise_sd=NOISE_SD)
    with_rest, without = _controller(*rest_features()), _controller(*feature_set(rest=False))
    scenario = paper.release(1.0)
    a = simulate(with_rest, plant, scenario, np.random.default_rng(5))
    b = simulate(without, plant, scenario, np.random.default_rng(5))
    assert np.array_equal(a.joint_command, b.joint_command)
    fig5 = paper.fig5()
    a = simulate(with_rest, plant, fig5, np.random.default_rng(6))
    b = simulate(without, plant, fig5, np.random.default_rng(6))
    settle = RestHold().settle_for(
        with_rest.batch.plan
    )  # the first command comes at 0.5 s, after 25 still samples
    assert np.array_equal(a.joint_command[:settle], b.joint_command[:settle])
    assert not np.array_equal(
        a.joint_command[settle : round(0.5 / paper.DT)], b.joint_command[settle : round(0.5 / paper.DT)]
    )


def test_the_configuration_file_round_trips_the_rest_model(tmp_path: Path) -> None:
    path = tmp_path / "c.toml"
    for config in (ControllerConfig(rest_hold=RestHold(settle=20)), ControllerConfig(rest_hold=None)):
        write_controller_config(config, path)
        assert read_controller_config(path) == config
    assert "rest_hold" not in [f.name for f in ControllerConfig(rest_hold=None).features()]
    path.write_text("[rest_hold]\nsettle = 0\n", encoding="utf-8")
    with pytest.raises(ValueError, match="rest_hold: settle"):
        read_controller_config(path)


def _pushed_session(seed: int) -> tuple[SessionRecord, PushSpec]:
    b = 4
    g = paper_synergy()
    ctl = BatchedSSHC(default_params(g, feedback_variance=0.05**2), b, features=rest_features())
    plant = BatchedKinematicHand(paper_hand(noise_sd=0.05), b)
    starts = random_push_starts(b, 0.5, seed)
    pushes = push_session(starts, paper.push_direction_along(), paper.PUSH_SIZE)
    commands = rest_session(0.5, 2)
    seeds = [[seed, i] for i in range(b)]
    return run_session(ctl, plant, paper.HALF_CLOSED, commands, seeds, pushes=pushes), pushes


def test_a_long_session_is_deterministic_and_finds_its_pushes() -> None:
    first, pushes = _pushed_session(3)
    again, _ = _pushed_session(3)
    for x, y in zip(first, again, strict=True):
        assert (x is None and y is None) or np.array_equal(x, y)
    metrics = push_metrics(first, pushes)
    retained, false = metrics["retained_fraction"], metrics["false_restarts_per_5min"]
    assert isinstance(retained, dict) and isinstance(false, dict)
    assert metrics["detected_fraction"] == 1.0
    assert retained["mean"] == pytest.approx(1.0, abs=0.2)
    assert false["worst"] == 0.0


def test_a_push_is_detected_while_the_feedback_shows_it() -> None:
    # Pushes held over steps 10-14 and 40-44; the feedback, one sample late, shows them over
    # 11-15 and 41-45. A restart at the first's step 10 is before the feedback showed it (and a
    # false restart: no push was seen yet, but it lies inside the push); one at the second's 45
    # is the last sample that shows it.
    n_steps, length = 200, 5
    restarts = np.zeros((2, n_steps), dtype=bool)
    restarts[0, 10] = True
    restarts[1, 45] = True
    along = np.zeros((2, n_steps))
    starts = np.array([[10, 40], [10, 40]])
    record = SessionRecord(np.zeros(4), np.zeros((2, 4, 2)), np.zeros((2, 4, 3)), restarts, along, None)
    metrics = push_metrics(record, PushSpec(starts, length, np.array([1.0, 0.0, 0.0]), 0.3))
    assert metrics["detected_fraction"] == 0.25  # of four pushes, the second trial's second


def test_the_push_directions_are_a_joint_alone_of_unit_mahalanobis_length() -> None:
    g = paper_synergy()
    jac = np.asarray(g.jacobian(paper.HALF_CLOSED))[None]
    r_f = 0.3 * np.eye(3)[None]
    rows, gain = (a[0] for a in push_directions(jac, r_f))  # (N, M): rows d^T C^-1; (M, N)
    covariance = 0.3 * np.linalg.inv(jac[0].T @ jac[0])
    np.testing.assert_allclose(np.einsum("km,mn,kn->k", rows, covariance, rows), 1.0, rtol=1e-12)
    # Each row's direction d = C row^T: joint n's is where a push of joint n alone puts the hand
    # on the manifold (the least-squares position of a unit change of that joint).
    directions = rows @ covariance
    for n in range(3):
        moved = np.linalg.lstsq(jac[0], np.eye(3)[n], rcond=None)[0]
        cosine = directions[n] @ moved / np.linalg.norm(directions[n]) / np.linalg.norm(moved)
        assert cosine == pytest.approx(1.0, abs=1e-12)
    # The gain is the least-squares position change of a joint residual.
    np.testing.assert_allclose(gain, np.linalg.pinv(jac[0]), atol=1e-12)
    # p2 moves the middle finger alone: the middle finger's direction is p2's.
    assert directions[0][0] == pytest.approx(0.0, abs=1e-12)
    # A joint the manifold does not move gets no direction.
    flat = np.concatenate([jac, np.zeros((1, 1, 2))], axis=1)
    padded = np.pad(r_f, ((0, 0), (0, 1), (0, 1)))
    padded[0, 3, 3] = 0.3
    assert np.array_equal(push_directions(flat, padded)[0][0, 3], np.zeros(2))


def test_the_cusum_is_pages_recursion_and_restarts_at_the_mean_since_its_onset() -> None:
    rng = np.random.default_rng(11)
    rows = np.array([[[1.0, 0.0]]])  # one direction: t = z_1 - ref_1, both signs
    size, threshold, steps = 0.5, 4.0, 120
    z = np.zeros((steps, 1, 2))
    z[:, 0, 0] = rng.normal(0.0, 1.0, steps) + np.where(np.arange(steps) >= 40, 1.0, 0.0)
    z[:, 0, 1] = rng.normal(0.0, 1.0, steps)
    tracks = cusum_start(1, 1, 2)
    reference: FloatArray = np.zeros((1, 2))
    up = down = 0.0
    since: list[np.ndarray] = []
    fired_at = None
    testing = np.ones(1, dtype=bool)
    for k in range(steps):
        tracks, reference, fired, moved = cusum_step(
            tracks, rows, z[k] - reference, z[k], reference, size, threshold, testing
        )
        if fired_at is None:
            t = float(z[k, 0, 0])
            up = max(0.0, up + size * t - size * size / 2.0)
            down = max(0.0, down - size * t - size * size / 2.0)
            since = [] if up == 0.0 else [*since, z[k, 0]]
            if max(up, down) > threshold:
                assert bool(fired[0]) and up > down
                fired_at = k
                np.testing.assert_allclose(reference[0], np.mean(since, axis=0), rtol=1e-12)
                absorbed = list(since)
            else:
                assert not fired[0] and not moved[0]
                np.testing.assert_allclose(tracks.value[0], [up, down], rtol=1e-12, atol=1e-15)
        else:
            # After the restart the reference is the running mean of every sample since the onset.
            absorbed.append(z[k, 0])
            assert bool(moved[0])
            np.testing.assert_allclose(reference[0], np.mean(absorbed, axis=0), rtol=1e-12)
    assert fired_at is not None and fired_at >= 40
    # Members not testing keep everything.
    again, ref, fired, moved = cusum_step(
        tracks, rows, z[0] - reference, z[0], reference, size, threshold, ~testing
    )
    assert not fired[0] and not moved[0] and np.array_equal(ref, reference)
    assert all(np.array_equal(a, b) for a, b in zip(again[:3], tracks[:3], strict=True))


def test_the_default_settle_is_twice_the_command_window_whatever_the_delays() -> None:
    # d_c = 10: a command window of 12 samples; the rest model holds from the 25th still sample.
    params = default_params(paper_synergy(), feedback_variance=0.3, d_c=10)
    ctl = SSHController(params)
    assert RestHold().settle_for(ctl.batch.plan) == 24
    rng = np.random.default_rng(2)
    g = paper_synergy()
    out = [ctl.step(g(np.zeros(2)) + rng.normal(0.0, 0.5, 3), np.zeros(2)) for _ in range(60)]
    assert ctl.summary()["rest_held_steps"] == 60 - 24
    assert np.array_equal(out[30], out[59])
    with pytest.raises(ValueError, match=r"rest_hold\.settle: must be at least the command window.s 12"):
        SSHController(params, features=rest_features(RestHold(settle=10)))
