"""The rest model's push test tuned to each direction's own signal-to-noise ratio (``push_size``)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from sshc._validate import FloatArray
from sshc.config import ControllerConfig, read_controller_config, write_controller_config
from sshc.controllers.sshc import SSHController
from sshc.estimation.defaults import default_params
from sshc.features.rest import RestHold
from sshc.features.rest_cusum import cusum_start, cusum_step, push_directions, push_geometry
from sshc.plants.kinematic import KinematicHand, paper_hand
from sshc.scenarios import paper
from sshc.scenarios.push_bank import bank_templates
from sshc.scenarios.push_bound import push_snr
from sshc.scenarios.simulate import Scenario, simulate
from sshc.synergy.base import Box
from sshc.synergy.linear import LinearSynergy, paper_synergy

NOISE_SD = float(np.sqrt(0.3))


@pytest.mark.parametrize("bad", [0.0, -0.3, float("nan"), float("inf"), True, "0.3", None])
def test_push_size_is_checked_by_name(bad: object) -> None:
    with pytest.raises(ValueError, match=r"^push_size: ") as info:
        RestHold(push_size=bad)  # type: ignore[arg-type]
    assert "\n" not in str(info.value)


def test_the_default_tunes_each_direction_and_per_direction_false_tunes_them_all() -> None:
    assert RestHold().per_direction and RestHold().push_size == 0.3 and RestHold().size == 0.55
    assert not RestHold(per_direction=False).per_direction
    with pytest.raises(ValueError, match=r"^per_direction: "):
        RestHold(per_direction=1)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match=r"^size: "):
        RestHold(size=0.0)


def test_each_directions_size_is_the_snr_of_its_joints_push_on_the_manifold() -> None:
    # Paper's hand at its noise: a 0.3 push of joint n shows push_size * l_n per sample on the
    # manifold, the length of the bank's template for it and the snr of push_bound.push_snr.
    g = paper_synergy()
    jac = np.asarray(g.jacobian(paper.HALF_CLOSED))[None]
    r_f = NOISE_SD**2 * np.eye(3)[None]
    rows, gain, length = push_geometry(jac, r_f)
    old_rows, old_gain = push_directions(jac, r_f)
    assert np.array_equal(rows, old_rows) and np.array_equal(gain, old_gain)
    sizes = 0.3 * length[0]
    bank = np.linalg.norm(bank_templates(g, 0.3, NOISE_SD, at=paper.HALF_CLOSED), axis=1)
    np.testing.assert_allclose(sizes, bank[:3], rtol=1e-12)
    for n in range(3):
        expected = push_snr(g, np.eye(3)[n], 0.3, NOISE_SD, at=paper.HALF_CLOSED)
        assert sizes[n] == pytest.approx(expected, rel=1e-12)
    # The middle finger's is the single size's 0.55; the index's and the thumb's 0.55 / sqrt(2).
    assert sizes[0] == pytest.approx(0.3 / NOISE_SD, rel=1e-12)
    np.testing.assert_allclose(sizes[1:], 0.3 / NOISE_SD / np.sqrt(2.0), rtol=1e-12)
    # A joint the manifold does not move has length 0 (its row is zero, its CUSUM never rises).
    flat = np.concatenate([jac, np.zeros((1, 1, 2))], axis=1)
    padded = np.pad(r_f, ((0, 0), (0, 1), (0, 1)))
    padded[0, 3, 3] = 0.3
    assert push_geometry(flat, padded)[2][0, 3] == 0.0


def test_the_cusums_take_each_directions_log_likelihood_ratio() -> None:
    # Two directions of sizes 0.3 and 0.8: CUSUM k (sign s) adds s size_k t_k - size_k^2 / 2.
    rng = np.random.default_rng(3)
    rows = np.array([[[1.0, 0.0], [0.0, 1.0]]])
    sizes = np.array([[0.3, 0.8]])
    threshold, steps = 1e9, 60  # never fires: the recursion alone
    tracks = cusum_start(1, 2, 2)
    reference: FloatArray = np.zeros((1, 2))
    testing = np.ones(1, dtype=bool)
    expected = np.zeros(4)
    for _ in range(steps):
        z = rng.normal(0.0, 1.0, (1, 2)) + np.array([[0.2, -0.4]])
        tracks, reference, fired, moved = cusum_step(
            tracks, rows, z - reference, z, reference, sizes, threshold, testing
        )
        t = np.concatenate([z[0], -z[0]])
        size = np.concatenate([sizes[0], sizes[0]])
        expected = np.maximum(0.0, expected + size * t - size * size / 2.0)
        np.testing.assert_allclose(tracks.value[0], expected, rtol=1e-12, atol=1e-15)
        assert not fired[0] and not moved[0]
    assert np.all(expected[[0, 3]] > 0.0)  # the drift +0.2, -0.4 shows on the first way of each
    # With every direction the same size, the per-direction call is the single-size call bit for bit.
    same = np.full((1, 2), 0.55)
    a = cusum_step(tracks, rows, z - reference, z, reference, same, 0.5, testing)
    b = cusum_step(tracks, rows, z - reference, z, reference, 0.55, 0.5, testing)
    assert all(np.array_equal(u, v) for u, v in zip(a[0], b[0], strict=True))
    assert all(np.array_equal(u, v) for u, v in zip(a[1:], b[1:], strict=True))


def _symmetric_hand() -> tuple[LinearSynergy, KinematicHand]:
    # Four joints in two pairs, each control moving one pair alike: every joint's push has the
    # same length on the manifold (leverage 1/2), so every direction's size is the same.
    w = 0.5 * np.array([[1.0, 0.0], [0.0, 1.0], [1.0, 0.0], [0.0, 1.0]])
    g = LinearSynergy(np.zeros(4), w, Box.uniform(2, -1.0, 1.0), Box.uniform(4, -1.0, 1.0))
    hand = KinematicHand(np.zeros(4), np.ones(4), Box.uniform(4, -1.0, 1.0), noise_sd=NOISE_SD, dt=paper.DT)
    return g, hand


def test_per_direction_sizes_equal_the_single_size_on_a_symmetric_map() -> None:
    g, hand = _symmetric_hand()
    jac = np.asarray(g.jacobian(np.zeros(2)))[None]
    length = push_geometry(jac, NOISE_SD**2 * np.eye(4)[None])[2][0]
    assert np.all(length == length[0])
    push_size = 0.3
    scenario = Scenario("rest", np.zeros((1500, 2)), np.zeros(2), dt=paper.DT)
    runs = []
    assert push_size * length[0] < RestHold().size  # the cap does not bind
    single = RestHold(threshold=4.0, size=float(push_size * length[0]), per_direction=False)
    for rest in (RestHold(threshold=4.0, push_size=push_size), single):
        ctl = SSHController(default_params(g, feedback_variance=NOISE_SD**2), features=(rest,))
        runs.append((simulate(ctl, hand, scenario, np.random.default_rng(8)), ctl.summary()))
    (a, a_summary), (b, b_summary) = runs
    assert a_summary["push_restarts"] > 0  # the low threshold makes the test fire on the noise
    assert a_summary == b_summary
    assert np.array_equal(a.joint_command, b.joint_command)


def test_the_configuration_file_round_trips_push_size(tmp_path: Path) -> None:
    path = tmp_path / "c.toml"
    for rest in (RestHold(), RestHold(push_size=0.2), RestHold(per_direction=False, threshold=12.0)):
        config = ControllerConfig(rest_hold=rest)
        write_controller_config(config, path)
        assert read_controller_config(path) == config
    path.write_text("[rest_hold]\npush_size = -1.0\n", encoding="utf-8")
    with pytest.raises(ValueError, match="rest_hold: push_size"):
        read_controller_config(path)


def test_at_low_noise_every_direction_takes_the_largest_size() -> None:
    # Paper's hand at sd 0.02: a 0.3 push of any finger shows 10-15 per sample, above the cap
    # ``size``, so every CUSUM takes 0.55: the single-size model bit for bit.
    sd = 0.02
    runs = []
    for per_direction in (True, False):
        rest = RestHold(threshold=3.0, per_direction=per_direction)
        ctl = SSHController(default_params(paper_synergy(), feedback_variance=sd**2), features=(rest,))
        traj = simulate(ctl, paper_hand(noise_sd=sd), paper.hold_noise(), np.random.default_rng(2))
        runs.append((traj, ctl.summary()))
    (a, a_summary), (b, b_summary) = runs
    assert a_summary["push_restarts"] > 0
    assert a_summary == b_summary
    assert np.array_equal(a.joint_command, b.joint_command)
