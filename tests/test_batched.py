"""Batched SSHCs agree with stepping each member alone through the dense ``sshc_step``.

Tolerance: the batched path runs other LAPACK/BLAS kernels (numpy's stacked Cholesky and LU solve,
batched matmul) than the dense reference (scipy's cho_factor/cho_solve, 2-D matmul), so results
differ by rounding only; 1e-12 absolute holds with margin for these O(1) states and O(1e-2)
covariances.

One exception is inherent: maps without analytic Jacobian (``nonlinear``, ``vectorised_fd``).
Forward differences divide any last-bit difference in ``G`` at the linearisation point (the prior
means differ by rounding; a vectorised ``evaluate_batch`` also rounds differently from ``__call__``)
by the step 1e-6, so the two Jacobians differ by ~1e-10 and the states by ~1e-11 to ~2e-9 over a
few hundred steps. Both are equally accurate (forward differences are only good to ~sqrt(eps)
anyway); those cases are checked at 1e-8.
"""

from __future__ import annotations

import numpy as np
import pytest

from sshc.estimation.batched import (
    BatchedParams,
    batched_initial_state,
    batched_step,
    stack_states,
    unstack_state,
)
from sshc.estimation.ekf import initial_state, sshc_step
from sshc.estimation.model import SSHCParams
from sshc.synergy import Box, LinearSynergy, SynergyMap, paper_synergy
from synthetic_maps import HalfTanhSynergy as TanhSynergy
from synthetic_maps import VectorisedAnalyticHalfTanhSynergy as AnalyticTanhSynergy
from synthetic_maps import VectorisedHalfTanhSynergy as VectorisedTanhSynergy
from synthetic_maps import random_spd

TOL = 1e-12
FD_TOL = 1e-8
STEPS = 300


def make_synergy(case: str, rng: np.random.Generator) -> SynergyMap:
    if case == "paper":
        return paper_synergy()
    if case == "mpl":
        m, n = 3, 20
        return LinearSynergy(
            rng.normal(scale=0.3, size=n),
            rng.normal(scale=0.5, size=(n, m)),
            Box.uniform(m, -1.0, 1.0),
            Box.uniform(n, -1.0, 1.0),
        )
    if case == "nonlinear":
        return TanhSynergy(rng.normal(scale=0.2, size=5), rng.normal(scale=0.6, size=(5, 3)))
    if case == "vectorised_fd":
        return VectorisedTanhSynergy(rng.normal(scale=0.2, size=5), rng.normal(scale=0.6, size=(5, 3)))
    if case == "analytic":
        return AnalyticTanhSynergy(rng.normal(scale=0.2, size=4), rng.normal(scale=0.6, size=(4, 2)))
    raise AssertionError(case)


def make_members(
    case: str, transition: str, size: int, rng: np.random.Generator, d_c: int = 3
) -> list[SSHCParams]:
    synergy = make_synergy(case, rng)
    m, n = synergy.n_controls, synergy.n_joints
    return [
        SSHCParams(
            synergy,
            q_p=random_spd(rng, m, 1e-4),
            q_v=random_spd(rng, m, 1e-2),
            r_f=random_spd(rng, n, 1e-3),
            r_c=random_spd(rng, m, 1e-2),
            d_c=d_c,
            transition=transition,  # type: ignore[arg-type]
        )
        for _ in range(size)
    ]


CASES = ("paper", "mpl", "nonlinear", "vectorised_fd", "analytic", "dc10")


@pytest.mark.parametrize("solver", ["lapack", "substitution", "inverse"])
@pytest.mark.parametrize("size", [1, 7])
@pytest.mark.parametrize("transition", ["paper", "shift"])
@pytest.mark.parametrize("case", CASES)
def test_batched_matches_dense_per_member(case: str, transition: str, size: int, solver: str) -> None:
    rng = np.random.default_rng([CASES.index(case), transition == "shift", size])
    members = make_members(
        "paper" if case == "dc10" else case, transition, size, rng, 10 if case == "dc10" else 3
    )
    bparams = BatchedParams(tuple(members))
    m, n = bparams.n_controls, bparams.n_joints
    singles = [initial_state(p, rng.uniform(-0.2, 0.2, size=m)) for p in members]
    bstate = stack_states(singles)
    g = bparams.synergy
    tol = FD_TOL if case in ("nonlinear", "vectorised_fd") else TOL
    for _ in range(STEPS):
        feedback = g.evaluate_batch(rng.uniform(-0.5, 0.5, size=(size, m))) + rng.normal(
            scale=0.05, size=(size, n)
        )
        command = rng.normal(scale=0.5, size=(size, m))
        bstate, out = batched_step(bparams, bstate, feedback, command, triangular_solve=solver)  # type: ignore[arg-type]
        assert out.shape == (size, n)
        for i, params in enumerate(members):
            singles[i], out_i = sshc_step(params, singles[i], feedback[i], command[i])
            np.testing.assert_allclose(bstate.x[i], singles[i].belief.x, rtol=0, atol=tol)
            np.testing.assert_allclose(bstate.P[i], singles[i].belief.P, rtol=0, atol=tol)
            np.testing.assert_allclose(out[i], out_i, rtol=0, atol=tol)
            np.testing.assert_array_equal(bstate.commands[i], singles[i].commands)


def test_inputs_untouched_and_round_trip() -> None:
    rng = np.random.default_rng(11)
    members = make_members("paper", "shift", 3, rng)
    bparams = BatchedParams(tuple(members))
    bstate = batched_initial_state(bparams, rng.uniform(size=(3, 2)))
    single = initial_state(members[1], bstate.x[1, :2])
    np.testing.assert_array_equal(unstack_state(bstate, 1).belief.P, single.belief.P)
    assert bstate.groups is not None and bstate.groups.size == 3  # three different Q, R
    snapshot = [a.copy() for a in bstate[:3]]
    feedback, command = rng.normal(size=(3, 3)), rng.normal(size=(3, 2))
    new, _ = batched_step(bparams, bstate, feedback, command)
    for before, after in zip(snapshot, bstate[:3], strict=True):
        np.testing.assert_array_equal(before, after)
    assert new.x.shape == (3, bparams.n_state)
    assert new.P.shape == (3, bparams.n_state, bparams.n_state)
    assert new.commands.shape == (3, bparams.n_slots, 2)


def test_rejects_mismatched_members() -> None:
    rng = np.random.default_rng(12)
    a = make_members("paper", "shift", 1, rng)[0]
    other_map = SSHCParams.from_variances(paper_synergy(), q_p=1e-4, q_v=1e-2, r_f=1e-3, r_c=1e-2)
    other_delay = SSHCParams.from_variances(a.synergy, q_p=1e-4, q_v=1e-2, r_f=1e-3, r_c=1e-2, d_c=4)
    with pytest.raises(ValueError, match="synergy"):
        BatchedParams((a, other_map))
    with pytest.raises(ValueError, match="d_c"):
        BatchedParams((a, other_delay))
    with pytest.raises(ValueError, match="at least one"):
        BatchedParams(())


def test_auto_solver_on_a_large_batch_matches_dense() -> None:
    rng = np.random.default_rng(13)
    members = make_members("paper", "shift", 20, rng)
    bparams = BatchedParams(tuple(members))
    singles = [initial_state(p, np.zeros(2)) for p in members]
    bstate = stack_states(singles)
    for _ in range(20):
        feedback, command = rng.normal(scale=0.3, size=(20, 3)), rng.normal(scale=0.5, size=(20, 2))
        bstate, out = batched_step(bparams, bstate, feedback, command)
        for i, params in enumerate(members):
            singles[i], out_i = sshc_step(params, singles[i], feedback[i], command[i])
            np.testing.assert_allclose(bstate.P[i], singles[i].belief.P, rtol=0, atol=TOL)
            np.testing.assert_allclose(out[i], out_i, rtol=0, atol=TOL)


def test_backend_argument() -> None:
    rng = np.random.default_rng(14)
    members = make_members("paper", "shift", 3, rng)
    bparams = BatchedParams(tuple(members))
    bstate = stack_states([initial_state(p, np.zeros(2)) for p in members])
    feedback, command = rng.normal(scale=0.3, size=(3, 3)), rng.normal(scale=0.5, size=(3, 2))
    with pytest.raises(ValueError, match="backend"):
        batched_step(bparams, bstate, feedback, command, backend="cuda")  # type: ignore[arg-type]
    from sshc.estimation.compiled import NUMBA_AVAILABLE

    if not NUMBA_AVAILABLE:
        with pytest.raises(ImportError, match="fast"):
            batched_step(bparams, bstate, feedback, command, backend="numba")
        return
    ref, out_ref = batched_step(bparams, bstate, feedback, command)
    new, out = batched_step(bparams, bstate, feedback, command, backend="numba")
    np.testing.assert_allclose(new.x, ref.x, rtol=0, atol=TOL)
    np.testing.assert_allclose(new.P, ref.P, rtol=0, atol=TOL)
    np.testing.assert_allclose(out, out_ref, rtol=0, atol=TOL)
