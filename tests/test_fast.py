"""The structure-aware step agrees with the dense reference ``sshc_step`` to 1e-9."""

from __future__ import annotations

import gc

import numpy as np
import pytest

from sshc.estimation.ekf import GaussianState, SSHCState, initial_state, sshc_step
from sshc.estimation.fast import (
    DENSE_TRANSITION_MAX,
    SMALL_STATE_MAX,
    SPLIT_SOLVE_MIN,
    fast_plan,
    fast_sshc_step,
    feedback_as_position,
)
from sshc.estimation.model import SSHCParams
from sshc.synergy import Box, LinearSynergy, SynergyMap, paper_synergy
from synthetic_maps import HalfTanhSynergy as TanhSynergy
from synthetic_maps import random_spd

TOL = 1e-9
STEPS = 1000


def random_linear(rng: np.random.Generator, m: int, n: int) -> LinearSynergy:
    return LinearSynergy(
        rng.normal(scale=0.3, size=n),
        rng.normal(scale=0.5, size=(n, m)),
        Box.uniform(m, -1.0, 1.0),
        Box.uniform(n, -1.0, 1.0),
    )


def make_params(case: str, transition: str, rng: np.random.Generator) -> SSHCParams:
    """Parameters with random full SPD Q and R blocks, so the block structure is really exercised."""
    d_f, d_c = 1, 3
    if case == "paper":
        synergy: SynergyMap = paper_synergy()
    elif case == "mpl":
        synergy = random_linear(rng, 3, 20)
    elif case == "nonlinear":
        synergy = TanhSynergy(rng.normal(scale=0.2, size=5), rng.normal(scale=0.6, size=(5, 3)))
    elif case == "dc0":
        synergy, d_c = paper_synergy(), 0
    elif case == "dc10":
        synergy, d_c = paper_synergy(), 10
    elif case == "no_delay":
        synergy, d_f, d_c = paper_synergy(), 0, 0
    elif case == "rank_deficient":  # N < M: the feedback cannot pin p down, so no reduced update
        synergy = random_linear(rng, 3, 2)
    elif case == "dc25":  # n = 56: the right-sided solve, dense prediction
        synergy, d_c = random_linear(rng, 2, 3), 25
    elif case == "dc45":  # n = 96: the block-gather prediction and the split solve
        synergy, d_c = random_linear(rng, 2, 3), 45
    else:
        raise AssertionError(case)
    m, n = synergy.n_controls, synergy.n_joints
    return SSHCParams(
        synergy,
        q_p=random_spd(rng, m, 1e-4),
        q_v=random_spd(rng, m, 1e-2),
        r_f=random_spd(rng, n, 1e-3),
        r_c=random_spd(rng, m, 1e-2),
        d_f=d_f,
        d_c=d_c,
        transition=transition,  # type: ignore[arg-type]
    )


CASES = ("paper", "mpl", "nonlinear", "dc0", "dc10", "no_delay", "rank_deficient")


@pytest.mark.parametrize("form", ["factored", "joseph"])
@pytest.mark.parametrize("transition", ["paper", "shift"])
@pytest.mark.parametrize("case", CASES)
def test_fast_matches_dense(case: str, transition: str, form: str) -> None:
    rng = np.random.default_rng([CASES.index(case), transition == "shift", form == "joseph"])
    params = make_params(case, transition, rng)
    m, n = params.n_controls, params.n_joints
    dense = fast = initial_state(params, rng.uniform(-0.2, 0.2, size=m))
    for _ in range(STEPS):
        feedback = params.synergy(rng.uniform(-0.5, 0.5, size=m)) + rng.normal(scale=0.05, size=n)
        command = rng.normal(scale=0.5, size=m)
        dense, out_dense = sshc_step(params, dense, feedback, command)
        fast, out_fast = fast_sshc_step(params, fast, feedback, command, covariance_form=form)  # type: ignore[arg-type]
        np.testing.assert_allclose(fast.belief.x, dense.belief.x, rtol=0, atol=TOL)
        np.testing.assert_allclose(fast.belief.P, dense.belief.P, rtol=0, atol=TOL)
        np.testing.assert_allclose(out_fast, out_dense, rtol=0, atol=TOL)
        np.testing.assert_array_equal(fast.commands, dense.commands)
    assert np.array_equal(fast.belief.P, fast.belief.P.T)


def test_types_shapes_and_inputs_untouched() -> None:
    rng = np.random.default_rng(3)
    params = make_params("mpl", "shift", rng)
    state = initial_state(params, np.zeros(params.n_controls))
    snapshot = (state.belief.x.copy(), state.belief.P.copy(), state.commands.copy())
    feedback, command = rng.normal(size=params.n_joints), rng.normal(size=params.n_controls)
    fb0, cmd0 = feedback.copy(), command.copy()
    new, out = fast_sshc_step(params, state, feedback, command)
    assert isinstance(new, SSHCState) and isinstance(new.belief, GaussianState)
    assert new.belief.x.shape == (params.n_state,)
    assert new.belief.P.shape == (params.n_state, params.n_state)
    assert new.commands.shape == (params.n_slots, params.n_controls)
    assert out.shape == (params.n_joints,)
    for before, after in zip(snapshot, (state.belief.x, state.belief.P, state.commands), strict=True):
        np.testing.assert_array_equal(before, after)
    np.testing.assert_array_equal(feedback, fb0)
    np.testing.assert_array_equal(command, cmd0)
    for arr in (new.belief.x, new.belief.P, new.commands):
        assert not np.shares_memory(arr, state.belief.P) and not np.shares_memory(arr, state.belief.x)


def test_plan_is_memoised_per_params_object() -> None:
    rng = np.random.default_rng(4)
    params = make_params("paper", "paper", rng)
    assert fast_plan(params) is fast_plan(params)
    other = make_params("paper", "paper", rng)
    assert fast_plan(other) is not fast_plan(params)
    np.testing.assert_array_equal(fast_plan(other).q_index, fast_plan(params).q_index)
    from sshc.estimation import fast_plan as plan_module

    key = id(other)
    del other
    gc.collect()
    assert key not in plan_module._PLANS or plan_module._PLANS[key][0]() is not None


def test_rejects_unknown_covariance_form() -> None:
    params = make_params("paper", "shift", np.random.default_rng(5))
    state = initial_state(params, np.zeros(2))
    with pytest.raises(ValueError, match="covariance_form"):
        fast_sshc_step(params, state, np.zeros(3), np.zeros(2), covariance_form="inverse")  # type: ignore[arg-type]


def test_refuses_adaptive_params() -> None:
    from dataclasses import replace

    adaptive = pytest.importorskip("sshc.estimation.adaptive")
    params = make_params("paper", "shift", np.random.default_rng(6))
    try:
        adaptive_params = replace(params, adaptive=adaptive.AdaptiveProcessNoise())
    except TypeError:
        pytest.skip("this SSHCParams has no default-constructible adaptive settings")
    with pytest.raises(NotImplementedError, match="adaptive"):
        fast_sshc_step(adaptive_params, initial_state(params, np.zeros(2)), np.zeros(3), np.zeros(2))


def test_outputs_are_fresh_and_steps_repeatable() -> None:
    """No hidden scratch: the same call twice gives the same result, outputs share no memory."""
    rng = np.random.default_rng(7)
    for case in ("paper", "nonlinear"):
        params = make_params(case, "shift", rng)
        state = initial_state(params, np.zeros(params.n_controls))
        feedback, command = rng.normal(size=params.n_joints), rng.normal(size=params.n_controls)
        first, out_first = fast_sshc_step(params, state, feedback, command)
        second, out_second = fast_sshc_step(params, state, feedback, command)
        np.testing.assert_array_equal(first.belief.x, second.belief.x)
        np.testing.assert_array_equal(first.belief.P, second.belief.P)
        np.testing.assert_array_equal(out_first, out_second)
        arrays = (first.belief.x, first.belief.P, first.commands, out_first)
        for i, a in enumerate(arrays):
            for b in (*arrays[i + 1 :], *second, second.belief.x, second.belief.P, out_second):
                if isinstance(b, np.ndarray):
                    assert not np.shares_memory(a, b)


@pytest.mark.parametrize("case", ["dc25", "dc45"])
@pytest.mark.parametrize("transition", ["paper", "shift"])
def test_large_state_matches_dense(case: str, transition: str) -> None:
    """n above SMALL_STATE_MAX: the right-sided solve; above the two thresholds, gathers and a split solve."""
    rng = np.random.default_rng([21, transition == "shift", case == "dc45"])
    params = make_params(case, transition, rng)
    plan = fast_plan(params)
    n_state = plan.n_state
    assert plan.reduced and n_state > SMALL_STATE_MAX
    if case == "dc25":
        assert plan.dense_transition and plan.split == 0
    else:
        assert n_state > DENSE_TRANSITION_MAX and not plan.dense_transition and n_state >= SPLIT_SOLVE_MIN
        assert 0 < plan.split < n_state and plan.split % params.n_controls == 0
    m, n = params.n_controls, params.n_joints
    dense = fast = initial_state(params, rng.uniform(-0.2, 0.2, size=m))
    for _ in range(150):
        feedback = params.synergy(rng.uniform(-0.5, 0.5, size=m)) + rng.normal(scale=0.05, size=n)
        command = rng.normal(scale=0.5, size=m)
        dense, out_dense = sshc_step(params, dense, feedback, command)
        fast, out_fast = fast_sshc_step(params, fast, feedback, command)
        np.testing.assert_allclose(fast.belief.x, dense.belief.x, rtol=0, atol=TOL)
        np.testing.assert_allclose(fast.belief.P, dense.belief.P, rtol=0, atol=TOL)
        np.testing.assert_allclose(out_fast, out_dense, rtol=0, atol=TOL)
        np.testing.assert_array_equal(fast.commands, dense.commands)
        assert np.array_equal(fast.belief.P, fast.belief.P.T)
    arrays = (fast.belief.x, fast.belief.P, fast.commands, out_fast)
    for i, a in enumerate(arrays):
        for b in arrays[i + 1 :]:
            assert not np.shares_memory(a, b)


def test_large_state_without_box_or_limits() -> None:
    """The augmented output of the larger-state step without the box projection and joint clipping."""
    from dataclasses import replace

    rng = np.random.default_rng(23)
    params = replace(make_params("dc25", "shift", rng), constrain_to_box=False, clip_output=False)
    m, n = params.n_controls, params.n_joints
    dense = fast = initial_state(params, np.zeros(m))
    for _ in range(50):
        feedback = params.synergy(rng.uniform(-2.0, 2.0, size=m)) + rng.normal(scale=0.05, size=n)
        command = rng.normal(scale=2.0, size=m)
        dense, out_dense = sshc_step(params, dense, feedback, command)
        fast, out_fast = fast_sshc_step(params, fast, feedback, command)
        np.testing.assert_allclose(fast.belief.x, dense.belief.x, rtol=0, atol=TOL)
        np.testing.assert_allclose(out_fast, out_dense, rtol=0, atol=TOL)


def test_which_update_is_used() -> None:
    """The reduced (H = I) update for linear maps that determine p; the full one otherwise."""
    rng = np.random.default_rng(9)
    assert fast_plan(make_params("paper", "shift", rng)).reduced
    assert fast_plan(make_params("mpl", "shift", rng)).reduced
    assert not fast_plan(make_params("nonlinear", "shift", rng)).reduced
    assert not fast_plan(make_params("rank_deficient", "shift", rng)).reduced
    # Two identical columns: W^T R_f^{-1} W is singular.
    weights = np.repeat(rng.normal(size=(5, 1)), 2, axis=1)
    assert feedback_as_position(weights, np.eye(5)) is None


def test_feedback_as_position() -> None:
    """T is the generalised least-squares left inverse of W and R_y its covariance."""
    rng = np.random.default_rng(10)
    weights = rng.normal(size=(6, 3))
    r_f = random_spd(rng, 6, 1e-2)
    result = feedback_as_position(weights, r_f)
    assert result is not None
    t_map, r_y = result
    np.testing.assert_allclose(t_map @ weights, np.eye(3), atol=1e-12)
    info = weights.T @ np.linalg.solve(r_f, weights)
    np.testing.assert_allclose(r_y, np.linalg.inv(info), rtol=1e-10)
    np.testing.assert_allclose(t_map, r_y @ weights.T @ np.linalg.inv(r_f), rtol=1e-9, atol=1e-12)
    assert np.array_equal(r_y, r_y.T)
