"""The one filter: every kernel against the reference, batches against single controllers, the memo."""

from __future__ import annotations

import numpy as np
import pytest

from sshc.controllers.sshc import BatchedSSHC, SSHController, default_features
from sshc.estimation.defaults import default_params
from sshc.estimation.filter import filter_step
from sshc.estimation.kernels import ReferenceKernel, StructuredKernel
from sshc.estimation.kernels.conformance import LAYOUTS, MAP_KINDS, UPDATE_FEATURES, check_kernel
from sshc.estimation.layout import initial_filter_state
from sshc.estimation.plan import filter_plan
from sshc.features import AdaptiveProcessNoise
from sshc.synergy.base import Box
from sshc.synergy.limited import JointLimitedSynergy
from sshc.synergy.linear import LinearSynergy, paper_synergy


@pytest.mark.parametrize("kernel", [StructuredKernel(), ReferenceKernel()], ids=lambda k: k.name)
def test_every_kernel_matches_the_reference_over_the_whole_matrix(kernel: object) -> None:
    cells = check_kernel(kernel)  # type: ignore[arg-type]
    assert len(cells) == len(MAP_KINDS) * len(UPDATE_FEATURES) * len(LAYOUTS)
    ok = [c for c in cells if c.status == "ok"]
    # Shared covariances apply to affine maps only; every other cell is supported and checked.
    assert {c.status for c in cells} == {"ok", "not applicable"}
    assert len(ok) == len(UPDATE_FEATURES) * (len(MAP_KINDS) * (len(LAYOUTS) - 1) + 1)


def test_a_kernel_that_does_not_support_a_feature_is_reported_not_skipped() -> None:
    class AffineOnly(StructuredKernel):
        name = "affine_only"
        supports = frozenset({"shared_layout", "missing_feedback", "missing_commands", "noise_scaling"})

    cells = check_kernel(AffineOnly())
    assert {c.status for c in cells if c.map_kind != "affine" and c.layout != "shared"} == {"unsupported"}


class OwnAffine(LinearSynergy):
    """A user's own affine map, not the library's class: it must get the fast paths too."""


def test_a_users_own_affine_map_is_asked_not_typed() -> None:
    g = paper_synergy()
    own = OwnAffine(g.origin, g.weights, g.control_box, g.joint_limits)
    plan = filter_plan(default_params(own, feedback_variance=0.3))
    assert plan.affine is not None and plan.reduction(0) is not None
    assert filter_plan(default_params(JointLimitedSynergy(g), feedback_variance=0.3)).affine is None


def _inputs(b: int, n: int, m: int, steps: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    feedback = rng.normal(0.0, 0.5, (steps, b, n)) + np.array([1.0, 1.0, -1.0])[:n]
    commands = np.where(rng.random((steps, b, m)) < 0.5, 0.0, rng.normal(0.0, 0.4, (steps, b, m)))
    return feedback, commands


@pytest.mark.parametrize(
    "features",
    [(), default_features(), (*default_features(), AdaptiveProcessNoise())],
    ids=["filter_alone", "default", "default_adaptive"],
)
def test_a_batch_equals_its_members_stepped_alone(features: tuple) -> None:
    params = default_params(paper_synergy(), feedback_variance=0.3)
    b, steps = 5, 400
    feedback, commands = _inputs(b, 3, 2, steps, seed=11)
    feedback[100:120, 2] = np.nan  # one member's feedback blacks out, with fault handling
    batch = BatchedSSHC(params, b, features=features)
    singles = [SSHController(params, features=features) for _ in range(b)]
    worst = 0.0
    for k in range(steps):
        fb = feedback[k] if features else np.nan_to_num(feedback[k], nan=1.0)
        out = batch.step(fb, commands[k])
        for i, single in enumerate(singles):
            worst = max(worst, float(np.max(np.abs(single.step(fb[i], commands[k, i]) - out[i]))))
            worst = max(worst, float(np.max(np.abs(single.position - batch.position[i]))))
    assert worst <= 1e-12, f"batched and single steps differ by {worst:.3g}"


def test_shared_covariances_are_only_a_layout() -> None:
    params = default_params(paper_synergy(), feedback_variance=0.3)
    plan = filter_plan(params)
    kernel = StructuredKernel()
    b = 6
    start = np.zeros((b, 2))
    shared = initial_filter_state(plan, start, share=True)
    member = initial_filter_state(plan, start, share=False)
    assert shared.P.shape[0] == 1 and member.P.shape[0] == b
    feedback, commands = _inputs(b, 3, 2, 300, seed=3)
    for k in range(300):
        shared, out_s = filter_step(kernel, plan, shared, feedback[k], commands[k])
        member, out_m = filter_step(kernel, plan, member, feedback[k], commands[k])
        np.testing.assert_allclose(out_s, out_m, rtol=0, atol=1e-12)
    assert shared.P.shape[0] == 1, "members with the same model keep sharing one covariance"
    np.testing.assert_allclose(shared.P[0], member.P[3], rtol=0, atol=1e-12)


@pytest.mark.parametrize(("m", "n", "d_c"), [(2, 3, 3), (2, 3, 10), (3, 20, 3)])
def test_the_factor_memo_changes_no_bit(m: int, n: int, d_c: int) -> None:
    """A step that reuses the memo's factors gives bit for bit what recomputing them gives."""
    rng = np.random.default_rng(m + n + d_c)
    if n == 3:
        g = paper_synergy()
    else:
        g = LinearSynergy(
            rng.normal(size=n), rng.normal(size=(n, m)), Box.uniform(m, -1, 1), Box.uniform(n, -9, 9)
        )
    # Two equal parameter objects: two plans, so one memo is used and the other always empty.
    plan_used = filter_plan(default_params(g, feedback_variance=0.05, d_c=d_c))
    plan_fresh = filter_plan(default_params(g, feedback_variance=0.05, d_c=d_c))
    assert plan_used is not plan_fresh
    kernel = StructuredKernel()
    start = np.zeros((2, m))
    used = initial_filter_state(plan_used, start)
    fresh = initial_filter_state(plan_fresh, start)
    feedback = rng.normal(0.0, 0.3, (600, 2, n)) + np.asarray(g(np.zeros(m)))
    commands = rng.normal(0.0, 0.2, (600, 2, m))
    hits = 0
    for k in range(600):
        before = len(plan_used.memo)
        used, out_used = filter_step(kernel, plan_used, used, feedback[k], commands[k])
        hits += len(plan_used.memo) == before and k > 0
        plan_fresh.memo.clear()
        fresh, out_fresh = filter_step(kernel, plan_fresh, fresh, feedback[k], commands[k])
        assert np.array_equal(out_used, out_fresh), k
        assert np.array_equal(used.x, fresh.x) and np.array_equal(used.P, fresh.P), k
    assert hits > 100, f"the covariance recursion should settle well within 600 steps ({hits} hits)"


def test_the_fused_step_of_the_filter_alone_is_the_composed_step_bit_for_bit() -> None:
    """Once its covariance has settled the filter alone takes the kernel's fused step: the same
    operations in the same order as the composed one, so the same bits."""
    g = paper_synergy()
    shell = SSHController(default_params(g, feedback_variance=0.3), features=())
    plan = filter_plan(default_params(g, feedback_variance=0.3))  # its own plan and memo
    kernel = StructuredKernel()
    state = initial_filter_state(plan, np.zeros((1, 2)))
    feedback, commands = _inputs(1, 3, 2, 1500, seed=21)
    fused = 0
    for k in range(1500):
        before = len(shell.batch.plan.memo)
        out = shell.step(feedback[k, 0], commands[k, 0])
        fused += k > 900 and len(shell.batch.plan.memo) == before
        state, expected = filter_step(kernel, plan, state, feedback[k], commands[k])
        assert np.array_equal(out, expected[0]), k
        assert np.array_equal(shell.state.x, state.x) and np.array_equal(shell.state.P, state.P), k
    assert fused > 500, "the settled steps should take the fused path"
