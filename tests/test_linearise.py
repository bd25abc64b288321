"""A map's linearisation: ``linearise_batch`` is ``evaluate_batch`` and ``jacobian_batch`` at once,
the plan remembers it without changing it, and the gate's test read from the update's factor is
the test it replaces."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.linalg import solve_triangular

from sshc import default_params, paper_synergy
from sshc.estimation.kernels.base import FeedbackPrecision
from sshc.estimation.plan import filter_plan
from sshc.features.gating import Gating, passes_first_test, passes_precision_test
from sshc.synergy.base import SynergyMap
from sshc.synergy.builtin import builtin_roc_tables
from sshc.synergy.limited import JointLimitedSynergy
from sshc.synergy.roc import CombinedRocSynergy, RocSynergy
from synthetic_maps import TanhSynergy, random_spd


def _maps() -> list[tuple[str, SynergyMap]]:
    tables = builtin_roc_tables()
    names = list(tables)
    combined = CombinedRocSynergy([tables[n] for n in names[:3]])
    return [
        ("paper", paper_synergy()),
        ("tanh", TanhSynergy(6, 2, seed=3)),
        ("tanh_differences", TanhSynergy(6, 2, seed=4, analytic=False)),
        ("roc", RocSynergy(tables[names[0]])),
        ("roc_pchip", RocSynergy(tables[names[0]], "pchip")),
        ("combined_roc", combined),
        ("limited_combined_roc", JointLimitedSynergy(combined)),
    ]


@pytest.mark.parametrize(("name", "g"), _maps(), ids=[n for n, _ in _maps()])
@pytest.mark.parametrize("size", [1, 4])
def test_linearise_batch_is_evaluate_and_jacobian_bit_for_bit(name: str, g: SynergyMap, size: int) -> None:
    rng = np.random.default_rng(0)
    box = g.control_box
    for trial in range(60):
        p = rng.uniform(box.lower - 0.1, box.upper + 0.1, (size, g.n_controls))
        if trial % 5 == 0:  # on the box's edges, where one-sided derivatives switch
            p[0] = box.upper if trial % 10 else box.lower
        value, jac = g.linearise_batch(p)
        assert value.shape == (size, g.n_joints) and jac.shape == (size, g.n_joints, g.n_controls)
        assert np.array_equal(value, g.evaluate_batch(p)), name
        assert np.array_equal(jac, g.jacobian_batch(p)), name


def test_roc_waypoints_give_the_same_value_one_at_a_time_as_in_a_batch() -> None:
    for table in builtin_roc_tables().values():
        g = RocSynergy(table)
        x = np.concatenate([table.waypoints, [0.0, 1.0, -0.5, 1.5], np.linspace(0.0, 1.0, 41)])
        batch = g.evaluate_batch(x[:, None])
        for i, xi in enumerate(x):
            assert np.array_equal(g.evaluate_batch(np.array([[xi]]))[0], batch[i])


def test_the_plan_remembers_linearisations_without_changing_them() -> None:
    g = TanhSynergy(5, 2, seed=1)
    plan = filter_plan(default_params(g, feedback_variance=0.1))
    rng = np.random.default_rng(2)
    points = [rng.normal(size=(1, 2)) for _ in range(8)]
    for p in points + points[::-1]:  # the second pass hits the memo for the last few
        value, jac = plan.linearise(p)
        assert np.array_equal(value, g.evaluate_batch(p)) and np.array_equal(jac, g.jacobian_batch(p))
        assert not value.flags.writeable and not jac.flags.writeable
    assert len(plan._linearised) <= 4


def test_the_gate_test_from_the_update_s_precision_is_the_first_test_of_the_gate() -> None:
    rng = np.random.default_rng(5)
    gating = Gating()
    outcomes = set()
    for trial in range(200):
        n, m = int(rng.integers(3, 21)), int(rng.integers(1, 3))
        variance = rng.uniform(0.5e-4, 2e-4, n)
        jac = rng.normal(size=(n, m))
        p_pp = random_spd(rng, m, 1e-4)
        s_f = jac @ p_pp @ jac.T + np.diag(variance)
        # Both forms a kernel may give: the whitener L_f^-1, and R_f^-1 - U K U^T (Woodbury).
        whitener = solve_triangular(np.linalg.cholesky(s_f), np.eye(n), lower=True)
        u = jac / variance[:, None]
        k = np.linalg.solve(np.eye(m) + p_pp @ (jac.T @ u), p_pp)
        innovation = rng.multivariate_normal(np.zeros(n), s_f)
        if trial % 2:  # one joint pushed out
            j = int(rng.integers(n))
            innovation[j] += rng.choice([-1.0, 1.0]) * rng.uniform(3.0, 8.0) * np.sqrt(s_f[j, j])
        expected = passes_first_test(gating, innovation, s_f, np.ones(n, dtype=bool))
        assert passes_precision_test(gating, innovation, FeedbackPrecision(whitener)) == expected
        low_rank = FeedbackPrecision(None, variance, u, k)
        assert passes_precision_test(gating, innovation, low_rank) == expected
        outcomes.add(expected)
    assert outcomes == {True, False}  # both answers were exercised
