"""The default controller's common-case paths give the general paths' results.

The step takes shortcuts where nothing unusual happens (the kernel's fused step under the
features, one member's tests on Python floats, the stall evidence added in runs, the noise median
from a sorted window, the gate's first test alone); each must give what the general path gives.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from sshc.controllers.sshc import BatchedSSHC, SSHController
from sshc.estimation.defaults import default_params
from sshc.estimation.kernels.reduced import feedback_nis
from sshc.features.base import replaced
from sshc.features.evidence import FeedbackPositions
from sshc.features.gating import Gating, gate_feedback, passes_first_test
from sshc.features.push import PushRestart, initial_push_tracks, measured_noise_scale, push_restart
from sshc.features.sets import push_features
from sshc.features.stall import (
    PENDING,
    StallRestart,
    advance_tracks,
    condition_tracks,
    initial_tracks,
    settled_tracks,
    stall_grids,
)
from sshc.synergy.base import Box, SynergyMap
from sshc.synergy.linear import LinearSynergy, paper_synergy

STEPS = 700
#: The median of chi-square with one degree of freedom (scipy.stats.chi2(1).median()).
CHI2_1_MEDIAN = 0.45493642311957283


def _faulty_streams(seed: int, steps: int = STEPS) -> tuple[np.ndarray, np.ndarray]:
    """Commanded motion with reversals and rests, a push, dropouts, spikes, missing and absurd
    commands and a silent decoder: every path of the step is taken."""
    rng = np.random.default_rng(seed)
    t = np.arange(steps)
    command = np.stack([0.6 * np.sin(2 * np.pi * t / 80.0), 0.5 * np.sin(2 * np.pi * t / 110.0)], axis=1)
    command[(t // 150) % 2 == 1] = 0.0
    feedback = 0.5 * np.sin(2 * np.pi * t / 200.0)[:, None] + rng.normal(0.0, 0.5, (steps, 3))
    feedback[300:360, 0] += 1.5
    feedback[rng.random((steps, 3)) < 0.05] = np.nan
    feedback[rng.random((steps, 3)) < 0.01] += 20.0
    feedback[500:503] = 1e6
    command[rng.random((steps, 2)) < 0.03] = np.nan
    command[600:620] = np.nan
    command[640] = 1e300
    return feedback, command


def test_the_fused_step_under_the_features_is_the_composed_step_bit_for_bit() -> None:
    params = default_params(paper_synergy(), feedback_variance=0.3)
    fused, composed = SSHController(params), SSHController(params)
    composed.batch._fused = None  # every step through predict, condition and finish
    feedback, command = _faulty_streams(1, 1500)  # long enough for the covariance to settle
    for k in range(1500):
        a = fused.step(feedback[k], command[k])
        b = composed.step(feedback[k], command[k])
        assert np.array_equal(a, b), k
        assert np.array_equal(fused.state.x, composed.state.x), k
        assert np.array_equal(fused.state.P, composed.state.P), k
    assert fused.summary() == composed.summary()


def test_one_member_is_a_batch_member() -> None:
    # One member takes the shortcuts on Python floats; members of a batch take the array paths.
    params = default_params(paper_synergy(), feedback_variance=0.3)
    streams = [_faulty_streams(seed) for seed in (2, 3, 4)]
    batch = BatchedSSHC(params, 3)
    singles = [SSHController(params) for _ in streams]
    for k in range(STEPS):
        out = batch.step(np.stack([s[0][k] for s in streams]), np.stack([s[1][k] for s in streams]))
        for b, (ctl, (fb, cmd)) in enumerate(zip(singles, streams, strict=True)):
            np.testing.assert_allclose(out[b], ctl.step(fb[k], cmd[k]), rtol=0, atol=1e-12, err_msg=f"{k}")
    assert batch.summary() == {
        key: sum(ctl.summary()[key] for ctl in singles)
        for key in batch.summary()
        if not key.endswith("_rate")
    } | {key: value for key, value in batch.summary().items() if key.endswith("_rate")}


def test_pending_stall_evidence_adds_up_as_sample_after_sample() -> None:
    box = paper_synergy().control_box
    grids = stall_grids(box, 0.002)
    rng = np.random.default_rng(5)
    start = np.array([[0.1, 0.2], [0.3, -0.2]])
    tracks = advance_tracks(
        grids, initial_tracks(grids, 2, 3), start, np.array([[1.0, -1.0], [1.0, 0.0]]), box, 0.02
    )
    expected = [ll.copy() for ll in tracks.log_likelihood]
    for _ in range(PENDING + 7):  # one full run and a part
        cov = np.stack([np.diag(rng.uniform(0.0, 0.02, 2)) for _ in range(2)])
        cov[1, 1, 1] = 0.0  # a coordinate no joint feels
        located = FeedbackPositions(rng.normal(0.5, 0.3, (2, 2)), np.linalg.pinv(cov), cov)
        # The one-by-one sum of the stall posterior (the module docstring of sshc.features.stall).
        for i, grid in enumerate(grids):
            var = cov[:, i, i]
            felt = var > 0.0
            prec = np.where(felt, 1.0 / np.where(felt, var, 1.0), 0.0)
            active = (tracks.direction[:, i] != 0.0) & felt
            if active.any():
                f = tracks.free[:, 0, i, None]
                stopped = np.where(
                    tracks.direction[:, i, None] > 0.0, np.minimum(f, grid), np.maximum(f, grid)
                )
                term = -0.5 * prec[:, None] * (located.positions[:, i, None] - stopped) ** 2
                expected[i] = expected[i] + np.where(active[:, None], term, 0.0)
        tracks = condition_tracks(grids, tracks, located)
        tracks = advance_tracks(grids, tracks, start, np.array([[1.0, -1.0], [1.0, 0.0]]), box, 0.02)
    settled = settled_tracks(grids, tracks)
    assert not settled.pending
    for got, want in zip(settled.log_likelihood, expected, strict=True):
        assert np.array_equal(got, want)


def test_the_sorted_noise_window_gives_numpys_median() -> None:
    settings = PushRestart(noise_window=30)
    rng = np.random.default_rng(6)
    r_f = 0.3 * np.eye(3)[None]
    tracks = initial_push_tracks(settings, 1, 2, 3)
    p = np.zeros((1, 2))
    located = FeedbackPositions(np.zeros((1, 2)), np.eye(2)[None], np.eye(2)[None])
    held = rng.normal(size=3)
    for k in range(200):
        y = rng.normal(size=3)
        if 80 <= k < 90:
            y[1] = held[1]  # a held reading: no second difference across it
        if k % 17 == 0:
            y[2] = np.nan  # a missing one
        tracks, _, _ = push_restart(
            settings, tracks, p, located, y[None], np.zeros((1, 2)), r_f, paper_synergy().control_box
        )
        if tracks.ordered is None:
            continue
        values = tracks.second_differences[0].ravel()
        usable = values[values > 0.0]
        median = float(np.median(usable)) if usable.size else 0.0
        want = max(median / (6.0 * CHI2_1_MEDIAN) / 0.3, 1e-6)
        assert measured_noise_scale(tracks, r_f)[0] == want, k
    assert tracks.ordered is not None


def test_the_gates_first_test_decides_as_the_whole_gate() -> None:
    gating = Gating()
    rng = np.random.default_rng(7)
    for trial in range(300):
        n = int(rng.integers(2, 8))
        a = rng.normal(size=(n, n))
        s_f = a @ a.T + 0.1 * np.eye(n)
        used = rng.random(n) < 0.8
        innovation = np.where(used, rng.normal(scale=float(rng.uniform(0.5, 4.0)), size=n), 0.0)
        result = gate_feedback(gating, innovation, s_f, used, np.zeros(n, dtype=np.int64), 0)
        quiet = not result.gated and not result.block_gated and not result.joint_run.any()
        if passes_first_test(gating, innovation, s_f, used):
            assert quiet and np.array_equal(result.accepted, used), trial
        elif used.any():
            assert result.gated or result.joint_run.any(), trial
    assert math.isfinite(gating.joint_threshold)


def test_stall_state_read_through_the_controller_is_settled() -> None:
    params = default_params(paper_synergy(), feedback_variance=0.3)
    ctl = SSHController(params, features=(StallRestart(),))
    for _ in range(10):
        ctl.step(np.array([0.5, 0.5, -0.5]), np.array([0.5, 0.0]))
    assert ctl.feature_state("stall_restart").tracks.pending == ()


def _rests_and_pushes(synergy: SynergyMap, sd: float, seed: int, steps: int) -> tuple[np.ndarray, np.ndarray]:
    """Feedback around the middle of the control box with pushes of one joint, and commands
    with long rests."""
    rng = np.random.default_rng(seed)
    n, m = synergy.n_joints, synergy.n_controls
    t = np.arange(steps)
    command = 0.4 * np.sin(2 * np.pi * t / 120.0)[:, None] * np.ones(m)
    command[(t // 300) % 2 == 1] = 0.0
    box = synergy.control_box
    posture = np.asarray(synergy(0.5 * (box.lower + box.upper)), dtype=np.float64)
    feedback = posture + rng.normal(0.0, sd, (steps, n))
    for start in range(350, steps, 600):
        feedback[start : start + 60, int(rng.integers(n))] += 6.0 * sd
    return feedback, command


def test_skipping_the_push_scan_changes_no_decision(monkeypatch: pytest.MonkeyPatch) -> None:
    # The bound of sshc.features.push_scan lets one member skip the scan; with the scan at every
    # sample instead, every output is the same, on an affine map and on the ROC tables.
    import sshc.features.push as push
    from sshc.synergy.builtin import builtin_roc_synergy
    from sshc.synergy.limited import JointLimitedSynergy

    cases = [
        (default_params(paper_synergy(), feedback_variance=0.3), 0.55),
        (
            default_params(
                JointLimitedSynergy(builtin_roc_synergy(("Power Grasp", "Tip Grasp"))), feedback_variance=4e-4
            ),
            0.02,
        ),
    ]
    for params, sd in cases:
        n = params.synergy.n_joints
        feedback, command = _rests_and_pushes(params.synergy, sd, 11, 2400)
        scans = {"skipping": 0, "scanning": 0}
        outputs = {}
        for mode in scans:
            calls = {"scan": 0}

            def counted(*args: object, _calls: dict[str, int] = calls, _scan: object = push.scan) -> object:
                _calls["scan"] += 1
                return _scan(*args)  # type: ignore[operator]

            monkeypatch.setattr(push, "scan", counted)
            if mode == "scanning":
                monkeypatch.setattr(push, "skipped", lambda *args: None)
            ctl = SSHController(params, features=push_features())
            outputs[mode] = (
                np.array([ctl.step(feedback[k], command[k]) for k in range(2400)]),
                ctl.summary(),
            )
            scans[mode] = calls["scan"]
            monkeypatch.undo()
        assert np.array_equal(outputs["skipping"][0], outputs["scanning"][0])
        assert outputs["skipping"][1] == outputs["scanning"][1]
        assert outputs["skipping"][1]["push_restarts"] > 0  # the pushes were found
        assert scans["skipping"] < 0.5 * scans["scanning"], (scans, n)  # and most scans were skipped


def test_the_precision_test_passes_only_where_the_first_test_does() -> None:
    from sshc.estimation.kernels.base import FeedbackPrecision
    from sshc.features.gating import passes_precision_test

    gating = Gating()
    rng = np.random.default_rng(8)
    agree = 0
    for trial in range(400):
        n, m = int(rng.integers(2, 12)), int(rng.integers(1, 4))
        jac = rng.normal(size=(n, m))
        a = rng.normal(size=(m, m))
        p_pp = a @ a.T + 0.05 * np.eye(m)
        variance = rng.uniform(0.1, 2.0, n)
        s_f = jac @ p_pp @ jac.T + np.diag(variance)
        u = jac / variance[:, None]
        k = np.linalg.inv(np.linalg.inv(p_pp) + jac.T @ u)  # Woodbury: S_f^-1 = R^-1 - U K U^T
        low_rank = FeedbackPrecision(None, variance, u, k)
        whitener = FeedbackPrecision(np.linalg.inv(np.linalg.cholesky(s_f)))
        innovation = rng.normal(scale=float(rng.uniform(0.5, 3.0)), size=n) * np.sqrt(np.diag(s_f))
        exact = passes_first_test(gating, innovation, s_f, np.ones(n, dtype=bool))
        for precision in (low_rank, whitener):
            quick = passes_precision_test(gating, innovation, precision)
            assert not quick or exact, trial  # never passes what the first test gates
            agree += quick == exact
    assert agree >= 0.99 * 800  # and disagrees only within the rounding margin


def test_stall_samples_located_together_are_those_located_one_by_one(monkeypatch: pytest.MonkeyPatch) -> None:
    # On a map that is not affine the stall posterior locates its evidence samples together, when
    # it is formed; located at every step instead, every output is the same bit for bit.
    from sshc.features.base import Step
    from sshc.synergy.builtin import builtin_roc_synergy
    from sshc.synergy.limited import JointLimitedSynergy

    synergy = JointLimitedSynergy(builtin_roc_synergy(("Power Grasp", "Tip Grasp")))
    params = default_params(synergy, feedback_variance=4e-4)
    feedback, command = _rests_and_pushes(synergy, 0.02, 12, 1500)
    feedback[rng_rows(1500, 0.03, 13)] = np.nan  # missing readings: located on fewer rows
    outputs = []
    for one_by_one in (False, True):
        if one_by_one:
            monkeypatch.setattr(Step, "has_evidence", property(lambda self: True))
        ctl = SSHController(params)
        outputs.append((np.array([ctl.step(feedback[k], command[k]) for k in range(1500)]), ctl.summary()))
    assert np.array_equal(outputs[0][0], outputs[1][0])
    assert outputs[0][1] == outputs[1][1] and outputs[0][1]["stall_restarts"] > 0


def rng_rows(steps: int, fraction: float, seed: int) -> np.ndarray:
    """A random mask of (steps, 20) entries, ``fraction`` of them set."""
    return np.random.default_rng(seed).random((steps, 20)) < fraction


def test_the_fused_step_of_an_unsettled_covariance_is_the_composed_step_bit_for_bit() -> None:
    # A covariance not in the memo: the fused step forms its factors as predict and condition do.
    rng = np.random.default_rng(11)
    for n, m, clear in ((3, 2, False), (6, 3, True), (4, 1, True)):
        synergy = LinearSynergy(
            rng.normal(scale=0.3, size=n),
            rng.normal(scale=0.5, size=(n, m)),
            Box.uniform(m, -1.0, 1.0),
            Box.uniform(n, -3.0, 3.0),
        )
        params = default_params(synergy, feedback_variance=0.2)
        for features in ((), None):
            kw = {} if features is None else {"features": features}
            fused, composed = SSHController(params, **kw), SSHController(params, **kw)
            composed.batch._fused = None
            command = 0.5 * np.sin(np.arange(300)[:, None] / np.array([17.0, 23.0, 31.0])[:m])
            feedback = rng.normal(0.0, 0.5, (300, n))
            for k in range(300):
                if clear:
                    fused.batch.plan.memo.clear()
                a = fused.step(feedback[k], command[k])
                assert np.array_equal(a, composed.step(feedback[k], command[k])), (n, k)
                assert np.array_equal(fused.state.x, composed.state.x), (n, k)
                assert np.array_equal(fused.state.P, composed.state.P), (n, k)


def test_the_nis_of_one_member_on_python_floats_is_einsums() -> None:
    rng = np.random.default_rng(12)
    for m, r in ((1, 0), (1, 1), (2, 1), (2, 2), (2, 3), (1, 3), (3, 3), (4, 4), (2, 5), (5, 1)):
        for _ in range(400):
            w = rng.normal(size=(1, m)) * 10.0 ** rng.uniform(-8, 8)
            residual = rng.normal(size=(1, r)) * 10.0 ** rng.uniform(-8, 8)
            expected = np.einsum("bi,bi->b", w, w) + np.einsum("bi,bi->b", residual, residual)
            assert np.array_equal(feedback_nis(w, residual), expected), (m, r)


def test_one_members_free_course_on_python_floats_is_the_batchs() -> None:
    box = paper_synergy().control_box
    grids = stall_grids(box, 0.002)
    rng = np.random.default_rng(13)
    for _ in range(300):
        tracks = initial_tracks(grids, 2, 3)
        direction = rng.choice([-1.0, 0.0, 1.0], size=(2, 2))
        free = rng.uniform(-1.2, 1.2, size=(2, 4, 2))
        free[rng.random((2, 4, 2)) < 0.2] = 0.0
        tracks = tracks._replace(direction=direction, free=np.clip(free, box.lower, box.upper))
        # a command that starts no track in the second member; some that hit the box exactly
        command = np.where(direction != 0.0, rng.normal(0.0, 50.0, (2, 2)), 0.0)
        command[rng.random((2, 2)) < 0.2] = -0.0
        p = rng.uniform(-1.0, 1.0, (2, 2))
        both = advance_tracks(grids, tracks, p, command, box, 0.01)
        one = advance_tracks(
            grids,
            tracks._replace(direction=direction[1:], free=tracks.free[1:]),
            p[1:],
            command[1:],
            box,
            0.01,
        )
        assert np.array_equal(one.free, both.free[1:])
        assert np.array_equal(np.signbit(one.free), np.signbit(both.free[1:]))


def test_a_replaced_state_is_the_named_tuples_replace() -> None:
    params = default_params(paper_synergy(), feedback_variance=0.3)
    ctl = SSHController(params)
    for name in ctl.feature_names:
        state = ctl.batch._feature_states[ctl.feature_names.index(name)]
        for field in state._fields:
            new = replaced(state, **{field: "changed"})
            assert type(new) is type(state)
            assert new == state._replace(**{field: "changed"})
