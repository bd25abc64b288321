"""The optional compiled (numba) step agrees with the dense reference; skipped without numba."""

from __future__ import annotations

import numpy as np
import pytest

from sshc.estimation import compiled
from sshc.estimation.batched import BatchedParams, stack_states
from sshc.estimation.ekf import initial_state, sshc_step
from sshc.estimation.model import SSHCParams
from sshc.synergy import Box, LinearSynergy, SynergyMap, paper_synergy
from synthetic_maps import HalfTanhSynergy as TanhSynergy
from synthetic_maps import VectorisedAnalyticHalfTanhSynergy as AnalyticTanhSynergy
from synthetic_maps import random_spd

pytestmark = pytest.mark.skipif(not compiled.NUMBA_AVAILABLE, reason="numba (the 'fast' extra) is absent")

TOL = 1e-9
# Maps without an analytic Jacobian: forward differences divide last-bit differences of the prior
# mean (the compiled prediction rounds differently from the dense F @ x) by the step 1e-6, so the
# states drift apart by ~1e-9 over hundreds of steps; both are equally accurate (tests/test_batched.py).
FD_TOL = 1e-8
STEPS = 300


def make_params(case: str, transition: str, rng: np.random.Generator) -> SSHCParams:
    """Random full SPD Q and R blocks for a few maps and delays."""
    d_f, d_c = 1, 3
    if case == "paper":
        synergy: SynergyMap = paper_synergy()
    elif case == "mpl":
        m, n = 3, 20
        synergy = LinearSynergy(
            rng.normal(scale=0.3, size=n),
            rng.normal(scale=0.5, size=(n, m)),
            Box.uniform(m, -1.0, 1.0),
            Box.uniform(n, -1.0, 1.0),
        )
    elif case == "nonlinear":
        synergy = TanhSynergy(rng.normal(scale=0.2, size=5), rng.normal(scale=0.6, size=(5, 3)))
    elif case == "analytic":
        synergy = AnalyticTanhSynergy(rng.normal(scale=0.2, size=4), rng.normal(scale=0.6, size=(4, 2)))
    elif case == "dc10":
        synergy, d_c = paper_synergy(), 10
    elif case == "dc20":  # n = 46 > SCRATCH_IN_OUTPUT_MAX: the kernel with its own scratch
        synergy, d_c = paper_synergy(), 20
    elif case == "no_delay":
        synergy, d_f, d_c = paper_synergy(), 0, 0
    elif case == "rank_deficient":  # N < M: the compiled joint update instead of the reduced one
        m, n = 3, 2
        synergy = LinearSynergy(
            rng.normal(scale=0.3, size=n),
            rng.normal(scale=0.5, size=(n, m)),
            Box.uniform(m, -1.0, 1.0),
            Box.uniform(n, -1.0, 1.0),
        )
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


CASES = ("paper", "mpl", "nonlinear", "analytic", "dc10", "dc20", "no_delay", "rank_deficient")


@pytest.mark.parametrize("transition", ["paper", "shift"])
@pytest.mark.parametrize("case", CASES)
def test_compiled_matches_dense(case: str, transition: str) -> None:
    rng = np.random.default_rng([CASES.index(case), transition == "shift", 7])
    params = make_params(case, transition, rng)
    m, n = params.n_controls, params.n_joints
    tol = FD_TOL if case == "nonlinear" else TOL
    dense = comp = initial_state(params, rng.uniform(-0.2, 0.2, size=m))
    snapshot = (comp.belief.x.copy(), comp.belief.P.copy(), comp.commands.copy())
    for step in range(STEPS):
        feedback = params.synergy(rng.uniform(-0.5, 0.5, size=m)) + rng.normal(scale=0.05, size=n)
        command = rng.normal(scale=0.5, size=m)
        dense, out_dense = sshc_step(params, dense, feedback, command)
        previous = comp
        comp, out_comp = compiled.compiled_sshc_step(params, comp, feedback, command)
        if step == 0:
            for before, after in zip(
                snapshot, (previous.belief.x, previous.belief.P, previous.commands), strict=True
            ):
                np.testing.assert_array_equal(before, after)
        np.testing.assert_allclose(comp.belief.x, dense.belief.x, rtol=0, atol=tol)
        np.testing.assert_allclose(comp.belief.P, dense.belief.P, rtol=0, atol=tol)
        np.testing.assert_allclose(out_comp, out_dense, rtol=0, atol=tol)
        np.testing.assert_array_equal(comp.commands, dense.commands)
    assert np.array_equal(comp.belief.P, comp.belief.P.T)


def _members(synergy: SynergyMap, size: int, rng: np.random.Generator) -> list[SSHCParams]:
    m, n = synergy.n_controls, synergy.n_joints
    return [
        SSHCParams(
            synergy,
            q_p=random_spd(rng, m, 1e-4),
            q_v=random_spd(rng, m, 1e-2),
            r_f=random_spd(rng, n, 1e-3),
            r_c=random_spd(rng, m, 1e-2),
        )
        for _ in range(size)
    ]


@pytest.mark.parametrize("case", ["linear", "analytic", "nonlinear"])
def test_compiled_batched_matches_single_and_dense(case: str) -> None:
    rng = np.random.default_rng([11, ["linear", "analytic", "nonlinear"].index(case)])
    if case == "linear":
        synergy: SynergyMap = make_params("mpl", "shift", rng).synergy
    elif case == "analytic":
        synergy = AnalyticTanhSynergy(rng.normal(scale=0.2, size=4), rng.normal(scale=0.6, size=(4, 2)))
    else:
        synergy = TanhSynergy(rng.normal(scale=0.2, size=5), rng.normal(scale=0.6, size=(5, 3)))
    members = _members(synergy, 5, rng)
    bparams = BatchedParams(tuple(members))
    m, n = bparams.n_controls, bparams.n_joints
    singles = [initial_state(p, rng.uniform(-0.2, 0.2, size=m)) for p in members]
    dense = list(singles)
    bstate = stack_states(singles)
    # Forward differences amplify last-bit differences of G (see tests/test_batched.py).
    tol = 1e-8 if case == "nonlinear" else 1e-12
    for _ in range(100):
        feedback = synergy.evaluate_batch(rng.uniform(-0.5, 0.5, size=(5, m))) + rng.normal(
            scale=0.05, size=(5, n)
        )
        command = rng.normal(scale=0.5, size=(5, m))
        bstate, out = compiled.compiled_batched_step(bparams, bstate, feedback, command)
        for i, params in enumerate(members):
            singles[i], out_i = compiled.compiled_sshc_step(params, singles[i], feedback[i], command[i])
            dense[i], out_d = sshc_step(params, dense[i], feedback[i], command[i])
            if case == "linear":  # the same kernel on each member: identical bit for bit
                np.testing.assert_array_equal(bstate.x[i], singles[i].belief.x)
                np.testing.assert_array_equal(bstate.P[i], singles[i].belief.P)
                np.testing.assert_array_equal(out[i], out_i)
            np.testing.assert_allclose(bstate.x[i], dense[i].belief.x, rtol=0, atol=tol)
            np.testing.assert_allclose(bstate.P[i], dense[i].belief.P, rtol=0, atol=tol)
            np.testing.assert_allclose(out[i], out_d, rtol=0, atol=tol)
            np.testing.assert_array_equal(bstate.commands[i], dense[i].commands)


def test_compiled_reports_indefinite_innovation_covariance() -> None:
    rng = np.random.default_rng(5)
    params = make_params("paper", "shift", rng)
    state = initial_state(params, np.zeros(2))
    bad = state._replace(belief=state.belief._replace(P=-np.eye(params.n_state)))
    with pytest.raises(np.linalg.LinAlgError, match="positive definite"):
        compiled.compiled_sshc_step(params, bad, np.zeros(3), np.zeros(2))


def test_compiled_refuses_adaptive_params() -> None:
    from dataclasses import replace

    adaptive = pytest.importorskip("sshc.estimation.adaptive")
    params = make_params("paper", "shift", np.random.default_rng(6))
    try:
        adaptive_params = replace(params, adaptive=adaptive.AdaptiveProcessNoise())
    except TypeError:
        pytest.skip("this SSHCParams has no default-constructible adaptive settings")
    with pytest.raises(NotImplementedError, match="adaptive"):
        compiled.compiled_sshc_step(
            adaptive_params, initial_state(params, np.zeros(2)), np.zeros(3), np.zeros(2)
        )


def test_box_is_respected() -> None:
    rng = np.random.default_rng(8)
    params = make_params("paper", "shift", rng)
    box: Box = params.synergy.control_box
    state = initial_state(params, np.zeros(2))
    for _ in range(50):
        state, _ = compiled.compiled_sshc_step(
            params, state, np.array([5.0, 5.0, -5.0]), np.array([-3.0, 3.0])
        )
        assert box.contains(state.belief.x[:2])


@pytest.mark.parametrize("case", ["paper", "rank_deficient"])
def test_compiled_outputs_are_disjoint(case: str) -> None:
    """The arrays returned are views of one new buffer that do not overlap, nor touch the inputs."""
    rng = np.random.default_rng(12)
    params = make_params(case, "shift", rng)
    state = initial_state(params, np.zeros(params.n_controls))
    new, out = compiled.compiled_sshc_step(
        params, state, rng.normal(size=params.n_joints), rng.normal(size=params.n_controls)
    )
    arrays = (new.belief.x, new.belief.P, new.commands, out)
    assert [a.shape for a in arrays] == [
        (params.n_state,),
        (params.n_state, params.n_state),
        (params.n_slots, params.n_controls),
        (params.n_joints,),
    ]
    for i, a in enumerate(arrays):
        for b in (*arrays[i + 1 :], state.belief.x, state.belief.P, state.commands):
            assert not np.shares_memory(a, b)


@pytest.mark.parametrize("case", ["paper", "dc20"])
def test_compiled_outputs_are_disjoint_and_repeatable(case: str) -> None:
    """The returned arrays are views of one buffer (with the scratch for small n) sharing no memory."""
    rng = np.random.default_rng([13, case == "dc20"])
    params = make_params(case, "shift", rng)
    state = initial_state(params, np.zeros(params.n_controls))
    feedback, command = rng.normal(size=params.n_joints), rng.normal(size=params.n_controls)
    first, out_first = compiled.compiled_sshc_step(params, state, feedback, command)
    second, out_second = compiled.compiled_sshc_step(params, state, feedback, command)
    np.testing.assert_array_equal(first.belief.x, second.belief.x)
    np.testing.assert_array_equal(first.belief.P, second.belief.P)
    np.testing.assert_array_equal(out_first, out_second)
    arrays = (first.belief.x, first.belief.P, first.commands, out_first)
    assert [a.shape for a in arrays] == [
        (params.n_state,),
        (params.n_state, params.n_state),
        (params.n_slots, params.n_controls),
        (params.n_joints,),
    ]
    for i, a in enumerate(arrays):
        for b in (*arrays[i + 1 :], second.belief.x, second.belief.P, second.commands, out_second):
            assert not np.shares_memory(a, b)
