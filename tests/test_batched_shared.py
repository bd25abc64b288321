"""Shared covariances and adaptive process noise in batches agree with stepping each member alone."""

from __future__ import annotations

import numpy as np
import pytest

from sshc.estimation.adaptive import AdaptiveProcessNoise
from sshc.estimation.batched import (
    BatchedParams,
    batched_initial_state,
    batched_output_position,
    batched_step,
    stack_states,
    unstack_state,
)
from sshc.estimation.batched_groups import (
    CovarianceGroups,
    covariance_sharable,
    expand_covariances,
    member_covariance,
    share_covariances,
)
from sshc.estimation.defaults import default_params
from sshc.estimation.ekf import initial_state, output_position, sshc_step
from sshc.estimation.fast import fast_sshc_step
from sshc.estimation.model import SSHCParams
from sshc.synergy import Box, LinearSynergy, paper_synergy
from synthetic_maps import AnalyticHalfTanhSynergy as AnalyticTanhSynergy

TOL = 1e-12


def _inputs(rng: np.random.Generator, size: int, g: object, k: int) -> tuple[np.ndarray, np.ndarray]:
    """Feedback near G of a wandering point, with a persistent offset now and then (pushes)."""
    m, n = g.n_controls, g.n_joints  # type: ignore[attr-defined]
    feedback = g.evaluate_batch(rng.uniform(-0.3, 1.2, size=(size, m)))  # type: ignore[attr-defined]
    feedback = feedback + rng.normal(scale=0.3, size=(size, n)) + (0.4 if (k // 40) % 2 else 0.0)
    return feedback, rng.normal(scale=1.0, size=(size, m))


@pytest.mark.parametrize("case", ["paper", "mpl"])
def test_shared_covariances_match_each_member_alone(case: str) -> None:
    rng = np.random.default_rng([21, case == "paper"])
    g = paper_synergy()
    if case == "mpl":  # M = 3, N = 20, a general linear map and box
        g = LinearSynergy(
            rng.normal(scale=0.3, size=20),
            rng.normal(scale=0.5, size=(20, 3)),
            Box.uniform(3, -1.0, 1.0),
            Box.uniform(20, -1.0, 1.0),
        )
    a = default_params(g)
    b = default_params(g, feedback_variance=0.1, q_p_scale=1e-3)
    same_as_a = default_params(g)  # another object with a's values: shares a's covariance
    members = [a, b, a, a, same_as_a, b, a]
    bparams = BatchedParams(tuple(members))
    assert covariance_sharable(bparams)
    start = rng.uniform(g.control_box.lower, g.control_box.upper, size=(len(members), g.n_controls))
    bstate = batched_initial_state(bparams, start)
    assert bstate.groups is not None and bstate.groups.size == 2 and bstate.P.shape[0] == 2
    np.testing.assert_array_equal(bstate.groups.index, [0, 1, 0, 0, 0, 1, 0])
    dense = [initial_state(p, start[i]) for i, p in enumerate(members)]
    fast = list(dense)
    for k in range(250):
        feedback, command = _inputs(rng, len(members), g, k)
        bstate, out = batched_step(bparams, bstate, feedback, command)
        position = batched_output_position(bparams, bstate)
        for i, params in enumerate(members):
            dense[i], out_d = sshc_step(params, dense[i], feedback[i], command[i])
            fast[i], out_f = fast_sshc_step(params, fast[i], feedback[i], command[i])
            for ref, ref_out in ((dense[i], out_d), (fast[i], out_f)):
                np.testing.assert_allclose(bstate.x[i], ref.belief.x, rtol=0, atol=TOL)
                np.testing.assert_allclose(member_covariance(bstate, i), ref.belief.P, rtol=0, atol=TOL)
                np.testing.assert_allclose(out[i], ref_out, rtol=0, atol=TOL)
            np.testing.assert_allclose(position[i], output_position(params, dense[i].belief.x), atol=TOL)
            np.testing.assert_array_equal(bstate.commands[i], dense[i].commands)
    assert bstate.P.shape[0] == 2
    single = unstack_state(bstate, 3)
    np.testing.assert_array_equal(single.belief.P, bstate.P[0])


def test_sharing_is_explicit_and_checked() -> None:
    rng = np.random.default_rng(22)
    g = paper_synergy()
    a, b = default_params(g), default_params(g, feedback_variance=0.1)
    bparams = BatchedParams((a, a, b))
    per_member = batched_initial_state(bparams, np.zeros((3, 2)), share=False)
    assert per_member.groups is None and per_member.P.shape[0] == 3
    shared = share_covariances(bparams, per_member)
    assert shared.groups is not None and shared.groups.size == 2
    np.testing.assert_array_equal(expand_covariances(shared).P, per_member.P)
    # Different covariances are never merged.
    p = per_member.P.copy()
    p[1, 0, 0] *= 2.0
    assert share_covariances(bparams, per_member._replace(P=p)).groups.size == 3  # type: ignore[union-attr]
    # Groups formed for other parameters are refused.
    wrong = shared._replace(
        groups=CovarianceGroups(np.array([0, 0, 0]), bparams.q_value[:1], bparams.r_value[:1])
    )
    feedback, command = rng.normal(size=(3, 3)), rng.normal(size=(3, 2))
    with pytest.raises(ValueError, match="Q or R"):
        batched_step(bparams, wrong._replace(P=shared.P[:1]), feedback, command)
    # A nonlinear map or adaptive noise cannot share.
    tanh = AnalyticTanhSynergy(rng.normal(scale=0.2, size=4), rng.normal(scale=0.6, size=(4, 2)))
    nonlinear = BatchedParams((SSHCParams.from_variances(tanh, q_p=1e-4, q_v=1e-2, r_f=1e-2, r_c=1e-2),) * 2)
    assert not covariance_sharable(nonlinear)
    assert batched_initial_state(nonlinear, np.zeros((2, 2))).groups is None
    with pytest.raises(ValueError, match="linear map"):
        share_covariances(nonlinear, batched_initial_state(nonlinear, np.zeros((2, 2))))
    adaptive = BatchedParams((default_params(g, adaptive=AdaptiveProcessNoise()),) * 2)
    assert not covariance_sharable(adaptive)
    with pytest.raises(ValueError, match="adaptive"):
        BatchedParams((a, default_params(g, adaptive=AdaptiveProcessNoise())))


@pytest.mark.parametrize("case", ["paper", "analytic"])
def test_adaptive_noise_matches_each_member_alone(case: str) -> None:
    rng = np.random.default_rng([23, case == "paper"])
    g = (
        paper_synergy()
        if case == "paper"
        else AnalyticTanhSynergy(rng.normal(scale=0.2, size=4), rng.normal(scale=0.6, size=(4, 2)))
    )
    settings = AdaptiveProcessNoise()
    members = [default_params(g, feedback_variance=v, adaptive=settings) for v in (0.3, 0.1, 0.3, 0.05)]
    bparams = BatchedParams(tuple(members))
    lo, hi = np.maximum(g.control_box.lower, -1.0), np.minimum(g.control_box.upper, 1.0)
    start = rng.uniform(lo, hi, size=(4, 2))
    bstate = batched_initial_state(bparams, start)
    assert bstate.groups is None and bstate.monitor is not None
    singles = [initial_state(p, start[i]) for i, p in enumerate(members)]
    grew = False
    for k in range(250):
        feedback, command = _inputs(rng, 4, g, k)
        bstate, out = batched_step(bparams, bstate, feedback, command)
        for i, params in enumerate(members):
            singles[i], out_i = sshc_step(params, singles[i], feedback[i], command[i])
            assert singles[i].monitor is not None and bstate.monitor is not None
            np.testing.assert_allclose(bstate.monitor[i], singles[i].monitor, rtol=0, atol=TOL)
            np.testing.assert_allclose(bstate.x[i], singles[i].belief.x, rtol=0, atol=TOL)
            np.testing.assert_allclose(bstate.P[i], singles[i].belief.P, rtol=0, atol=TOL)
            np.testing.assert_allclose(out[i], out_i, rtol=0, atol=TOL)
        grew = grew or bool(np.any(np.abs(bstate.monitor) > 0.2))
    assert grew  # the persistent offsets drove the noise scale above 1
    round_trip = unstack_state(stack_states([unstack_state(bstate, i) for i in range(4)]), 2)
    np.testing.assert_array_equal(round_trip.monitor, bstate.monitor[2])  # type: ignore[index]


def test_numba_backend_with_groups_and_adaptive() -> None:
    rng = np.random.default_rng(24)
    g = paper_synergy()
    bparams = BatchedParams((default_params(g),) * 3)
    bstate = batched_initial_state(bparams, np.zeros((3, 2)))
    feedback, command = rng.normal(size=(3, 3)), rng.normal(size=(3, 2))
    ref, out_ref = batched_step(bparams, bstate, feedback, command)
    new, out = batched_step(bparams, bstate, feedback, command, backend="numba")  # numpy, groups
    np.testing.assert_array_equal(new.x, ref.x)
    np.testing.assert_array_equal(out, out_ref)
    adaptive = BatchedParams((default_params(g, adaptive=AdaptiveProcessNoise()),) * 3)
    with pytest.raises(NotImplementedError, match="adaptive"):
        batched_step(
            adaptive, batched_initial_state(adaptive, np.zeros((3, 2))), feedback, command, backend="numba"
        )
