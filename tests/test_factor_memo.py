"""The memo of the innovation covariance's factor changes no result, bit for bit.

With a linear map and fixed noise the SSHC's covariance recursion does not depend on the data and
settles on a fixed point; from then on the structure-aware step (numpy, :class:`FactorMemo`) and
the compiled step reuse the last step's factor of ``S`` (and ``P+``). These tests run the same
inputs with the memo always cleared (every step computed in full), with a fresh memo, and with a
memo left over from an earlier run, and require identical bits; and the same for the gains that a
batch of members sharing one covariance reuses (:class:`sshc.estimation.batched_shared.GainMemo`).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pytest

from sshc.estimation import compiled
from sshc.estimation.batched import BatchedParams, batched_initial_state, batched_step
from sshc.estimation.batched_shared import shared_plan
from sshc.estimation.ekf import SSHCState, initial_state, sshc_step
from sshc.estimation.fast import SMALL_STATE_MAX, fast_plan, fast_sshc_step
from sshc.estimation.model import SSHCParams
from sshc.synergy import Box, LinearSynergy, paper_synergy

STEPS = 300
NOT_SETTLED = "the covariance recursion did not settle in 300 steps here: the memo was not reused"
Step = Callable[[SSHCParams, SSHCState, np.ndarray, np.ndarray], tuple[SSHCState, np.ndarray]]


def make_params(d_c: int, n_joints: int) -> SSHCParams:
    rng = np.random.default_rng(d_c)
    if n_joints == 3 and d_c == 3:
        synergy = paper_synergy()
    else:
        synergy = LinearSynergy(
            rng.normal(scale=0.3, size=n_joints),
            rng.normal(scale=0.5, size=(n_joints, 2)),
            Box.uniform(2, -1.0, 1.0),
            Box.uniform(n_joints, -1.0, 1.0),
        )
    return SSHCParams.from_variances(synergy, q_p=1e-4, q_v=1e-2, r_f=1e-3, r_c=1e-2, d_f=1, d_c=d_c)


def inputs(params: SSHCParams) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(1)
    feedback = params.synergy.evaluate_batch(rng.uniform(-0.5, 0.5, size=(STEPS, params.n_controls)))
    feedback = feedback + rng.normal(scale=0.05, size=feedback.shape)
    return feedback, rng.normal(scale=0.5, size=(STEPS, params.n_controls))


def run(step: Step, params: SSHCParams, forget: Callable[[], None] | None = None) -> list[np.ndarray]:
    feedback, command = inputs(params)
    state = initial_state(params, np.zeros(params.n_controls))
    trace = []
    for k in range(STEPS):
        if forget is not None:
            forget()
        state, q = step(params, state, feedback[k], command[k])
        trace += [state.belief.x, state.belief.P, q]
    return trace


def assert_identical(a: list[np.ndarray], b: list[np.ndarray]) -> None:
    assert len(a) == len(b)
    for u, v in zip(a, b, strict=True):
        assert u.tobytes() == v.tobytes()


# d_c = 3 and 10 take the small reduced update, 25 the larger one (n = 56); with 20 joints the
# recursion ends on a cycle of rounding rather than a point.
@pytest.mark.parametrize(("d_c", "n_joints"), [(3, 3), (10, 3), (25, 3), (3, 20)])
def test_numpy_memo_changes_no_bit(d_c: int, n_joints: int) -> None:
    params = make_params(d_c, n_joints)
    assert fast_plan(params).reduced
    memo = fast_plan(params).factor_memo

    def forget() -> None:
        memo.recent = ()

    full = run(fast_sshc_step, params, forget)
    fresh = run(fast_sshc_step, params)
    # If the covariance settled (a fixed point or a cycle of at most FACTOR_MEMO_SIZE), the last
    # steps reused a factor...
    settled = any(entry[0] == full[-2].tobytes() for entry in memo.recent)
    leftover = run(fast_sshc_step, params)  # ... and this run starts with that memo
    assert_identical(full, fresh)
    assert_identical(full, leftover)
    # and the memo did not make the step drift from the dense reference
    dense = run(sshc_step, make_params(d_c, n_joints))
    worst = max(float(np.max(np.abs(u - v))) for u, v in zip(full, dense, strict=True))
    assert worst <= 1e-9
    if not settled:  # rounding differs between machines; here it settles for every case
        pytest.skip(NOT_SETTLED)


def test_numpy_memo_on_repeated_calls() -> None:
    """The same state stepped again (the memo's factor, then its stored ``P+``) gives the same bits."""
    params = make_params(3, 3)
    feedback, command = inputs(params)
    state = initial_state(params, np.zeros(params.n_controls))
    results = [fast_sshc_step(params, state, feedback[0], command[0]) for _ in range(4)]
    for later in results[1:]:
        assert later[0].belief.P.tobytes() == results[0][0].belief.P.tobytes()
        assert later[0].belief.x.tobytes() == results[0][0].belief.x.tobytes()
        assert later[1].tobytes() == results[0][1].tobytes()
    assert fast_plan(params).factor_memo.recent[0][2] is not None  # P+ was stored at the first reuse


def test_numpy_memo_returns_private_arrays() -> None:
    """A step that reuses the memo hands out a copy of ``P+``: writing into it changes nothing later."""
    params = make_params(3, 3)
    feedback, command = inputs(params)
    state = initial_state(params, np.zeros(params.n_controls))
    for k in range(STEPS - 1):
        state, _ = fast_sshc_step(params, state, feedback[k], command[k])
    first, _ = fast_sshc_step(params, state, feedback[-1], command[-1])
    first.belief.P[...] = np.nan
    second, _ = fast_sshc_step(params, state, feedback[-1], command[-1])
    assert np.all(np.isfinite(second.belief.P))


@pytest.mark.skipif(not compiled.NUMBA_AVAILABLE, reason="numba (the 'fast' extra) is absent")
@pytest.mark.parametrize("d_c", [3, 10])
def test_compiled_memo_changes_no_bit(d_c: int) -> None:
    params = make_params(d_c, 3)
    assert params.n_state <= compiled.SCRATCH_IN_OUTPUT_MAX
    full_params = make_params(d_c, 3)  # its own plan, its memo cleared before every step
    compiled.compiled_sshc_step(
        full_params, initial_state(full_params, np.zeros(2)), np.zeros(3), np.zeros(2)
    )
    memo = compiled.factor_memo(full_params)

    def forget() -> None:
        memo[0] = 0.0

    full = run(compiled.compiled_sshc_step, full_params, forget)
    fresh = run(compiled.compiled_sshc_step, params)
    used = compiled.factor_memo(params)
    n = params.n_state
    settled = used[0] == 1.0 and used[1 : 1 + n * n].tobytes() == full[-2].tobytes()
    leftover = run(compiled.compiled_sshc_step, params)
    assert_identical(full, fresh)
    assert_identical(full, leftover)
    numpy_path = run(fast_sshc_step, make_params(d_c, 3))
    worst = max(float(np.max(np.abs(u - v))) for u, v in zip(full, numpy_path, strict=True))
    assert worst <= 1e-12
    if not settled:  # the compiled memo keeps fixed points only
        pytest.skip(NOT_SETTLED)


def test_small_and_large_paths_are_both_covered() -> None:
    assert make_params(10, 3).n_state <= SMALL_STATE_MAX < make_params(25, 3).n_state


def test_shared_batch_gain_memo_changes_no_bit() -> None:
    """The shared-covariance batch reuses its gains at the fixed point; bit for bit the same."""
    params = make_params(3, 3)
    members = 4
    bparams = BatchedParams((params,) * members)
    rng = np.random.default_rng(2)
    feedback = rng.normal(scale=0.3, size=(STEPS, members, 3))
    command = rng.normal(scale=0.5, size=(STEPS, members, 2))
    memo = shared_plan(bparams).gains_memo

    def trajectory(forget: bool) -> list[np.ndarray]:
        state = batched_initial_state(bparams, np.zeros((members, 2)))
        assert state.groups is not None
        trace = []
        for k in range(STEPS):
            if forget:
                memo.recent = ()
            state, q = batched_step(bparams, state, feedback[k], command[k])
            trace += [state.x, state.P, q]
        return trace

    full = trajectory(forget=True)
    reused = trajectory(forget=False)
    # The recursion ended on a short cycle, whose covariances are all in the memo: it was reused.
    settled = any(entry[1] == full[-2].tobytes() for entry in memo.recent[1:])
    assert_identical(full, reused)
    reused[-2][...] = np.nan  # a returned covariance is the caller's own
    assert_identical(full[:-2], trajectory(forget=False)[:-2])
    if not settled:
        pytest.skip(NOT_SETTLED)
