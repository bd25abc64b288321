"""The robust update: masked rows, gating, factorisation failures, and P's health over 10^6 steps.

The 10^6-step check runs the pure covariance recursion of the robust step (prediction, then the
Joseph-form update on the surviving rows), which for a linear G does not depend on the data, only
on which rows survive. It runs four filters (two stacks on two processes), with row
masks drawn from the fault scenarios' processes; the first steps are checked against
:func:`masked_condition_on` itself. The data path (gating, NaN, G faults) is exercised over fewer
steps in ``test_safe_controller.py``.
"""

from __future__ import annotations

import multiprocessing
import time
from concurrent.futures import ProcessPoolExecutor

import numpy as np
import pytest

from sshc.estimation.adaptive import AdaptiveProcessNoise
from sshc.estimation.defaults import default_params
from sshc.estimation.ekf import (
    GaussianState,
    condition_on,
    initial_state,
    measurement_model,
    predict,
    sshc_step,
)
from sshc.estimation.model import SSHCParams
from sshc.estimation.robust import (
    RobustSettings,
    factor_with_jitter,
    gate_feedback,
    masked_condition_on,
    robust_initial_state,
    robust_step,
)
from sshc.synergy.linear import paper_synergy


def _prior(params: SSHCParams, seed: int) -> tuple[GaussianState, np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    a = rng.normal(size=(params.n_state, params.n_state))
    prior = GaussianState(
        rng.normal(size=params.n_state) * 0.1, a @ a.T * 1e-3 + np.eye(params.n_state) * 1e-4
    )
    _h, big_h = measurement_model(params, prior.x)
    return prior, rng.normal(size=params.n_measurement) * 0.3, big_h


def test_all_rows_valid_is_condition_on(paper_params: SSHCParams) -> None:
    prior, e, big_h = _prior(paper_params, 0)
    ref = condition_on(paper_params, prior, e, big_h)
    got = masked_condition_on(prior, e, big_h, paper_params.R, np.ones(paper_params.n_measurement, bool))
    np.testing.assert_allclose(got.posterior.x, ref.x, rtol=0, atol=1e-12)
    np.testing.assert_allclose(got.posterior.P, ref.P, rtol=0, atol=1e-12)
    assert got.jitter == 0.0 and not got.skipped


def test_dropped_rows_match_a_textbook_update_on_the_rest(paper_params: SSHCParams) -> None:
    prior, e, big_h = _prior(paper_params, 1)
    valid = np.ones(paper_params.n_measurement, bool)
    valid[[1, 4, 9]] = False
    e_nan = e.copy()
    e_nan[~valid] = np.nan  # dropped entries are never read
    got = masked_condition_on(prior, e_nan, big_h, paper_params.R, valid).posterior
    h, r = big_h[valid], paper_params.R[np.ix_(valid, valid)]
    gain = prior.P @ h.T @ np.linalg.inv(h @ prior.P @ h.T + r)
    np.testing.assert_allclose(got.x, prior.x + gain @ e[valid], atol=1e-12)
    np.testing.assert_allclose(got.P, prior.P - gain @ h @ prior.P, atol=1e-12)


def test_no_rows_left_is_a_prediction_only(paper_params: SSHCParams) -> None:
    prior, e, big_h = _prior(paper_params, 2)
    got = masked_condition_on(prior, e, big_h, paper_params.R, np.zeros(paper_params.n_measurement, bool))
    assert got.posterior is prior


def test_factorisation_jitter_and_failure() -> None:
    spd = np.array([[2.0, 0.5], [0.5, 1.0]])
    factor, jitter = factor_with_jitter(spd, (1e-10, 1e-8))
    assert factor is not None and jitter == 0.0
    singular = np.ones((3, 3))  # PSD, rank 1: needs a diagonal load
    factor, jitter = factor_with_jitter(singular, (1e-10, 1e-8, 1e-6))
    assert factor is not None and jitter > 0.0
    for bad in (np.full((2, 2), np.nan), -np.eye(2)):
        factor, jitter = factor_with_jitter(bad, (1e-10,))
        assert factor is None and np.isnan(jitter)


def test_failed_update_is_skipped_and_recorded(paper_params: SSHCParams) -> None:
    prior, e, big_h = _prior(paper_params, 3)
    valid = np.ones(paper_params.n_measurement, bool)
    broken = GaussianState(prior.x, -np.eye(paper_params.n_state))  # S not positive definite
    got = masked_condition_on(broken, e, big_h, paper_params.R * 1e-9, valid, inflation=0.1)
    assert got.skipped and not got.repaired
    np.testing.assert_array_equal(got.posterior.x, prior.x)
    nan_p = GaussianState(prior.x, np.full_like(prior.P, np.nan))
    fallback = np.eye(paper_params.n_state) * 2.0
    got = masked_condition_on(nan_p, e, big_h, paper_params.R, valid, fallback=fallback)
    assert got.skipped and got.repaired
    np.testing.assert_array_equal(got.posterior.P, fallback)


def test_gate_rejects_one_spiking_joint_only() -> None:
    settings = RobustSettings()
    s_f = np.eye(3) * 0.3
    e = np.array([0.1, 5.0, -0.2])  # +5 on joint 1: 9 sd
    gate = gate_feedback(settings, e, s_f, np.ones(3, bool), np.zeros(3, np.int64), 0)
    assert gate.gated == (1,) and gate.accepted.tolist() == [True, False, True]
    assert not gate.block_gated and gate.nis_dof == 2
    clean = gate_feedback(
        settings, np.array([0.3, -0.4, 0.2]), s_f, np.ones(3, bool), np.zeros(3, np.int64), 0
    )
    assert clean.gated == () and clean.accepted.all() and clean.joint_run.tolist() == [0, 0, 0]


def test_gate_readmits_a_persistent_change_and_huber_weights() -> None:
    settings = RobustSettings(readmit_after=3)
    s_f, e, run, block = np.eye(3) * 0.3, np.array([0.0, 4.0, 0.0]), np.zeros(3, np.int64), 0
    accepted = []
    for _ in range(5):
        gate = gate_feedback(settings, e, s_f, np.ones(3, bool), run, block)
        run, block = gate.joint_run, gate.block_run
        accepted.append(bool(gate.accepted[1]))
    assert accepted == [False, False, False, True, True]
    huber = gate_feedback(RobustSettings(huber=True), e, s_f, np.ones(3, bool), np.zeros(3, np.int64), 0)
    assert huber.accepted.all() and huber.weighted == (1,)
    assert huber.r_scale[1] == pytest.approx(4.0 / np.sqrt(0.3) / 4.0)


def test_a_readmitted_joint_is_not_gated_again_by_one_noisy_pass() -> None:
    settings = RobustSettings(readmit_after=3)
    s_f, run = np.eye(3) * 0.3, np.zeros(3, np.int64)
    change, calm = np.array([0.0, 4.0, 0.0]), np.zeros(3)
    accepted = []
    for e in [change] * 5 + [calm] + [change] * 2 + [calm] * 4 + [change]:
        gate = gate_feedback(settings, e, s_f, np.ones(3, bool), run, 0)
        run = gate.joint_run
        accepted.append(bool(gate.accepted[1]))
    # Gated three times, then read; one pass does not make it gateable again; the count is capped
    # at 6, so four passes in a row bring it below 3 (reset to 0) and the next failure is gated.
    assert accepted == [False, False, False] + [True] * 9 + [False]
    assert run.tolist() == [0, 1, 0]


def test_false_rejection_rate_matches_the_documented_threshold() -> None:
    rng = np.random.default_rng(5)
    settings, s_f = RobustSettings(), np.array([[0.3, 0.05, 0.0], [0.05, 0.3, 0.02], [0.0, 0.02, 0.3]])
    chol = np.linalg.cholesky(s_f)
    samples = 20000
    rejected = 0
    for e in rng.normal(size=(samples, 3)) @ chol.T:
        rejected += len(gate_feedback(settings, e, s_f, np.ones(3, bool), np.zeros(3, np.int64), 0).gated)
    # 6.3e-5 per joint and sample: about 4 expected here.
    assert rejected <= 15


@pytest.mark.parametrize("adaptive", [None, AdaptiveProcessNoise()])
def test_clean_inputs_reproduce_the_plain_step(adaptive: AdaptiveProcessNoise | None) -> None:
    params = default_params(paper_synergy(), adaptive=adaptive)
    rng = np.random.default_rng(7)
    plain = initial_state(params, np.array([0.3, -0.2]))
    robust = robust_initial_state(params, plain)
    settings = RobustSettings()
    for _ in range(200):
        fb, cmd = paper_synergy()(np.array([0.3, -0.2])) + rng.normal(0, 0.5, 3), rng.normal(0, 0.3, 2)
        plain, _ = sshc_step(params, plain, fb, cmd)
        window = np.concatenate([robust.filter.commands[1:], cmd[None]])
        robust, diag = robust_step(params, settings, robust, fb, window)
        assert diag.gated_joints == () and not diag.block_gated
    np.testing.assert_allclose(robust.filter.belief.x, plain.belief.x, rtol=0, atol=1e-12)
    np.testing.assert_allclose(robust.filter.belief.P, plain.belief.P, rtol=0, atol=1e-12)


def test_settings_are_validated() -> None:
    for kwargs, message in [
        ({"joint_threshold": 0.0}, "joint_threshold"),
        ({"nis_false_alarm": 1.0}, "nis_false_alarm"),
        ({"readmit_after": 0}, "readmit_after"),
        ({"jitter": (-1.0,)}, "jitter"),
        ({"huber": 1}, "huber"),
    ]:
        with pytest.raises(ValueError, match=message):
            RobustSettings(**kwargs)  # type: ignore[arg-type]


# -- 10^6 steps -----------------------------------------------------------------------------

LONG_RUN_STEPS = 1_000_000


def _long_run_settings() -> list[SSHCParams]:
    """Every distinct filter the scenarios run on the paper's hand: the defaults (all paper and
    fault scenarios), the paper's transition, the frontier's extreme Q_p scales, and the adaptive
    SSHC at its largest Q_p (nominal 3e-5 times max_scale 1e3)."""
    g = paper_synergy()
    return [
        default_params(g),
        default_params(g, transition="paper"),
        default_params(g, q_p_scale=1e-5),
        default_params(g, q_p_scale=3e-5 * 1e3),
    ]


def _mask_pool(n_joints: int, n_meas: int, rng: np.random.Generator) -> np.ndarray:
    """Row masks of the fault scenarios: clean, 30% dropouts, blackout, one dead joint, a gated
    joint, missing command components, and the watchdog hold (no feedback)."""
    pool = [np.ones(n_meas, bool)] * 8
    for _ in range(40):
        m = np.ones(n_meas, bool)
        m[:n_joints] = rng.random(n_joints) >= 0.3
        pool.append(m)
    blackout = np.ones(n_meas, bool)
    blackout[:n_joints] = False
    pool += [blackout] * 4
    for j in range(n_joints):
        m = np.ones(n_meas, bool)
        m[j] = False
        pool += [m] * 2
    for _ in range(8):
        m = np.ones(n_meas, bool)
        m[n_joints:] = rng.random(n_meas - n_joints) >= 0.2
        pool.append(m)
    return np.array(pool)


def _chain(which: list[int], seed: int, steps: int, check_steps: int = 0) -> tuple[float, float]:
    """Run the covariance recursion of the filters ``which`` of :func:`_long_run_settings` for
    ``steps`` steps as one stack; return the worst ``min eig / max eig`` and the worst relative
    symmetry error seen (checked every 10^4 steps). The first ``check_steps`` steps are compared
    with :func:`masked_condition_on` itself."""
    params = [_long_run_settings()[i] for i in which]
    n, n_meas, n_joints = params[0].n_state, params[0].n_measurement, params[0].n_joints
    rng = np.random.default_rng(seed)
    pool = _mask_pool(n_joints, n_meas, rng)
    f = np.stack([s.F for s in params])
    f_t = np.ascontiguousarray(np.swapaxes(f, 1, 2))
    q = np.stack([s.Q for s in params])
    big_h = measurement_model(params[0], np.zeros(n))[1]  # linear G: the same H for every filter
    r = params[0].R
    valid = pool.astype(np.float64)
    h_m = big_h[None] * valid[:, :, None]
    h_mt = np.ascontiguousarray(np.swapaxes(h_m, 1, 2))
    r_m = r[None] * (valid[:, :, None] * valid[:, None, :]) + np.eye(n_meas)[None] * (1.0 - valid)[:, None, :]
    eye = np.eye(n)
    draws = rng.integers(len(pool), size=(steps, len(params)))
    p = np.stack([initial_state(s, np.zeros(2)).belief.P for s in params])
    check = [initial_state(s, np.zeros(2)).belief for s in params]
    worst_min_eig, worst_sym = np.inf, 0.0
    b_n, b_m = (len(params), n, n), (len(params), n_meas, n)
    tmp, prior, a, post = (np.empty(b_n) for _ in range(4))
    hp, s_k, kr = np.empty(b_m), np.empty((len(params), n_meas, n_meas)), np.empty((len(params), n, n_meas))
    for k in range(steps):
        idx = draws[k]
        hk, hkt, rk = h_m.take(idx, axis=0), h_mt.take(idx, axis=0), r_m.take(idx, axis=0)
        # predict (ekf.predict): F P F^T + Q, symmetrised
        np.matmul(f, p, out=tmp)
        np.matmul(tmp, f_t, out=prior)
        prior += q
        np.add(prior, np.swapaxes(prior, 1, 2), out=tmp)
        tmp *= 0.5
        prior, tmp = tmp, prior
        # update on the surviving rows (masked_condition_on): Joseph form, symmetrised
        np.matmul(hk, prior, out=hp)
        np.matmul(hp, hkt, out=s_k)
        s_k += rk
        gain_t = np.linalg.solve(s_k, hp)
        gain = np.swapaxes(gain_t, 1, 2)
        np.matmul(gain, hk, out=a)
        np.subtract(eye, a, out=a)
        np.matmul(a, prior, out=tmp)
        np.matmul(tmp, np.swapaxes(a, 1, 2), out=post)
        np.matmul(gain, rk, out=kr)
        np.matmul(kr, gain_t, out=tmp)
        post += tmp
        p = np.empty(b_n)
        np.add(post, np.swapaxes(post, 1, 2), out=p)
        p *= 0.5
        if k < check_steps:  # the same recursion through the library's masked update (rows dropped)
            for b, s in enumerate(params):
                got = masked_condition_on(predict(s, check[b]), np.zeros(n_meas), big_h, r, pool[idx[b]])
                check[b] = got.posterior
                np.testing.assert_allclose(p[b], check[b].P, rtol=0, atol=1e-12 * np.abs(p[b]).max())
        if k % 10_000 == 0 or k == steps - 1:
            eig = np.linalg.eigvalsh(p)
            assert np.all(eig[:, 0] > 0.0), f"P lost positive definiteness at step {k}"
            worst_min_eig = min(worst_min_eig, float((eig[:, 0] / eig[:, -1]).min()))
            sym = np.abs(p - np.swapaxes(p, 1, 2)).max(axis=(1, 2)) / np.abs(p).max(axis=(1, 2))
            worst_sym = max(worst_sym, float(sym.max()))
    return worst_min_eig, worst_sym


def test_long_run_recursion_matches_the_library_update() -> None:
    _chain([0, 1, 2, 3], seed=11, steps=300, check_steps=300)


@pytest.mark.slow
def test_covariance_stays_symmetric_positive_definite_for_a_million_steps() -> None:
    """10^6 steps of every filter; the four filters run as two stacks on two processes."""
    start = time.perf_counter()
    context = multiprocessing.get_context("fork")
    with ProcessPoolExecutor(max_workers=2, mp_context=context) as pool:
        futures = [
            pool.submit(_chain, which, 11 + i, LONG_RUN_STEPS) for i, which in enumerate(([0, 1], [2, 3]))
        ]
        results = [fut.result() for fut in futures]
    worst_min_eig = min(r[0] for r in results)
    worst_sym = max(r[1] for r in results)
    assert worst_sym <= 1e-12
    assert worst_min_eig > 0.0
    print(
        f"10^6 steps x 4 filters: min eig/max eig {worst_min_eig:.3e}, symmetry error {worst_sym:.1e}, "
        f"{time.perf_counter() - start:.1f} s"
    )
