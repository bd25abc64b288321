"""The estimator against independent oracles: filterpy's EKF and a textbook linear Kalman filter."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from filterpy.kalman import ExtendedKalmanFilter

from sshc.controllers.sshc import SSHController
from sshc.estimation.defaults import default_params
from sshc.estimation.ekf import (
    GaussianState,
    initial_state,
    joint_command,
    measurement_model,
    output_position,
    predict,
    sshc_step,
    update,
)
from sshc.estimation.model import SSHCParams, transition_matrix
from sshc.synergy.base import forward_difference_jacobian
from sshc.synergy.linear import paper_synergy
from synthetic_maps import TanhSynergy


def _inputs(params: SSHCParams, steps: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    feedback = rng.normal(0.0, 0.5, (steps, params.n_joints))
    commands = rng.normal(0.0, 0.5, (steps, params.n_controls))
    return feedback, commands


def test_transition_matrices_follow_eq17_and_the_shift() -> None:
    m, slots, dt = 2, 5, 0.02
    paper = transition_matrix(m, slots, dt, "paper")
    shift = transition_matrix(m, slots, dt, "shift")
    eye = np.eye(m)
    for f in (paper, shift):
        np.testing.assert_array_equal(f[:m, :m], eye)
        np.testing.assert_array_equal(f[:m, m : 2 * m], eye * dt)
    # Eq. 17 as printed: every velocity slot keeps itself.
    np.testing.assert_array_equal(paper[m:, m:], np.eye(m * slots))
    # Shift: slot j takes slot j+1, the newest slot keeps itself.
    x = np.arange(m * (1 + slots), dtype=float)
    moved = shift @ x
    np.testing.assert_array_equal(moved[m : m * slots], x[2 * m :])
    np.testing.assert_array_equal(moved[m * slots :], x[m * slots :])


def _filterpy_reference(params: SSHCParams, jac_fn, feedback, commands, p0, var):
    """filterpy's EKF on the identical model: same F, Q, R; H assembled here from G's Jacobian."""
    n, m_ctl, n_j = params.n_state, params.n_controls, params.n_joints
    ekf = ExtendedKalmanFilter(dim_x=n, dim_z=params.n_measurement)
    ekf.F = np.array(params.F)
    ekf.Q = np.array(params.Q)
    ekf.R = np.array(params.R)
    ekf.x = np.zeros((n, 1))
    ekf.x[:m_ctl, 0] = p0
    ekf.P = np.eye(n) * var

    def hx(x):
        col = x[:, 0]
        return np.concatenate([params.synergy(col[:m_ctl]), col[m_ctl:]])[:, None]

    def h_jac(x):
        big = np.zeros((params.n_measurement, n))
        big[:n_j, :m_ctl] = jac_fn(x[:m_ctl, 0])
        big[n_j:, m_ctl:] = np.eye(n - m_ctl)
        return big

    window = np.zeros((params.n_slots, m_ctl))
    outputs, states = [], []
    for fb, cmd in zip(feedback, commands, strict=True):
        window = np.vstack([window[1:], cmd])
        ekf.predict()
        ekf.update(np.concatenate([fb, window.ravel()])[:, None], h_jac, hx)
        x = ekf.x[:, 0]
        p_out = x[:m_ctl] + params.dt * x[m_ctl:].reshape(params.n_slots, m_ctl).sum(axis=0)
        outputs.append(params.synergy(p_out))
        states.append((x.copy(), ekf.P.copy()))
    return outputs, states


KERNEL_NAMES = ("reference", "structured")


@pytest.mark.parametrize("transition", ["paper", "shift"])
@pytest.mark.parametrize("nonlinear", [False, True])
def test_sshc_matches_filterpy_over_1000_steps(transition: str, nonlinear: bool) -> None:
    if nonlinear:
        g = TanhSynergy(5, 2, seed=7)
        jac_fn = lambda p: g.w * (1.0 - np.tanh(p) ** 2)  # noqa: E731
    else:
        g = paper_synergy()
        jac_fn = lambda p: np.array([[-1.0, -1.0], [-1.0, 0.0], [1.0, 0.0]])  # noqa: E731
    params = SSHCParams.from_variances(
        g, q_p=1e-3, q_v=1e-2, r_f=0.3, r_c=1e-2, transition=transition, constrain_to_box=False
    )  # type: ignore[arg-type]
    feedback, commands = _inputs(params, 1000, seed=1)
    p0 = np.array([0.2, -0.1])
    ref_out, ref_states = _filterpy_reference(params, jac_fn, feedback, commands, p0, 1e-2)
    state = initial_state(params, p0, position_variance=1e-2, velocity_variance=1e-2)
    # The dense single step and the one filter on both kernels (as the filter alone).
    shells = [SSHController(params, features=(), kernel=k, initial_variance=1e-2) for k in KERNEL_NAMES]
    for shell in shells:
        shell.reset(p0)
    worst = 0.0
    for k in range(1000):
        state, out = sshc_step(params, state, feedback[k], commands[k])
        x_ref, p_ref = ref_states[k]
        q_ref = np.clip(ref_out[k], g.joint_limits.lower, g.joint_limits.upper)
        runs = [(state.belief.x, state.belief.P, out)]
        runs += [(s.state.x[0], s.state.P[0], s.step(feedback[k], commands[k])) for s in shells]
        runs[1:] = [(s.state.x[0], s.state.P[0], o) for s, (_, _, o) in zip(shells, runs[1:], strict=True)]
        for x, p, q in runs:
            worst = max(
                worst,
                float(np.max(np.abs(x - x_ref))),
                float(np.max(np.abs(p - p_ref))),
                float(np.max(np.abs(q - q_ref))),
            )
    assert worst < 1e-9, f"largest difference from filterpy: {worst:.3e}"


def test_linear_map_equals_textbook_kalman_filter() -> None:
    """With a linear G the EKF is a linear KF: z = H x + c with constant H."""
    g = paper_synergy()
    params = SSHCParams.from_variances(g, q_p=1e-3, q_v=1e-2, r_f=0.3, r_c=1e-2, constrain_to_box=False)
    feedback, commands = _inputs(params, 300, seed=2)
    n, m_ctl, n_j = params.n_state, params.n_controls, params.n_joints
    big_h = np.zeros((params.n_measurement, n))
    big_h[:n_j, :m_ctl] = g.weights
    big_h[n_j:, m_ctl:] = np.eye(n - m_ctl)
    offset = np.concatenate([g.origin, np.zeros(n - m_ctl)])
    x, cov = np.zeros(n), np.eye(n) * 1e-4
    state = initial_state(params, np.zeros(2))
    window = np.zeros((params.n_slots, m_ctl))
    for k in range(300):
        window = np.vstack([window[1:], commands[k]])
        z = np.concatenate([feedback[k], window.ravel()])
        x, cov = params.F @ x, params.F @ cov @ params.F.T + params.Q
        s = big_h @ cov @ big_h.T + params.R
        gain = np.linalg.solve(s, big_h @ cov).T
        x = x + gain @ (z - big_h @ x - offset)
        cov = (np.eye(n) - gain @ big_h) @ cov
        state, _ = sshc_step(params, state, feedback[k], commands[k])
        np.testing.assert_allclose(state.belief.x, x, rtol=0, atol=1e-10)
        np.testing.assert_allclose(state.belief.P, cov, rtol=0, atol=1e-10)


def test_numerical_jacobian_costs_m_evaluations_and_matches_analytic(tanh_synergy: TanhSynergy) -> None:
    calls = []

    class Counting(TanhSynergy):
        def __call__(self, p):
            calls.append(1)
            return super().__call__(p)

    g = Counting(5, 2, seed=3, analytic=False)
    p = np.array([0.3, -0.7])
    numeric = forward_difference_jacobian(g, p, g(p))
    assert len(calls) == 1 + g.n_controls
    np.testing.assert_allclose(numeric, tanh_synergy.jacobian(p), atol=1e-5)
    params = SSHCParams.from_variances(g, q_p=1e-3, q_v=1e-2, r_f=0.3, r_c=1e-2)
    calls.clear()
    _, big_h = measurement_model(params, np.concatenate([p, np.zeros(params.n_state - 2)]))
    # G(p) for h, then the map's own forward differences: G(p) and M shifted evaluations.
    assert len(calls) == 2 + g.n_controls, "h and H must cost 2 + M evaluations of G"
    np.testing.assert_array_equal(big_h[g.n_joints :, 2:], np.eye(params.n_state - 2))


def test_output_is_eq19_position_through_g(paper_params: SSHCParams) -> None:
    paper_params = replace(paper_params, constrain_to_box=False)
    rng = np.random.default_rng(4)
    x = rng.normal(size=paper_params.n_state)
    m = paper_params.n_controls
    expected_p = x[:m] + paper_params.dt * sum(
        x[m * (1 + j) : m * (2 + j)] for j in range(paper_params.n_slots)
    )
    np.testing.assert_allclose(output_position(paper_params, x), expected_p, atol=1e-15)
    np.testing.assert_allclose(
        joint_command(paper_params, x), np.clip(paper_params.synergy(expected_p), -1.0, 1.0), atol=1e-15
    )


@pytest.mark.parametrize("kernel", ["reference", "structured"])
def test_controller_shell_agrees_with_pure_step(paper_params: SSHCParams, kernel: str) -> None:
    """The filter alone (no features) on either kernel is the dense reference step, to rounding."""
    feedback, commands = _inputs(paper_params, 200, seed=5)
    ctl = SSHController(paper_params, features=(), kernel=kernel)
    state = initial_state(paper_params, np.zeros(2))
    for fb, cmd in zip(feedback, commands, strict=True):
        state, out_pure = sshc_step(paper_params, state, fb, cmd)
        np.testing.assert_allclose(ctl.step(fb, cmd), out_pure, rtol=0, atol=1e-9)
    np.testing.assert_allclose(ctl.state.P[0], state.belief.P, rtol=0, atol=1e-9)
    np.testing.assert_allclose(ctl.state.x[0], state.belief.x, rtol=0, atol=1e-9)


def test_controller_refuses_an_unknown_kernel(paper_params: SSHCParams) -> None:
    with pytest.raises(ValueError, match="kernel"):
        SSHController(paper_params, kernel="sparse")
    with pytest.raises(ValueError, match="kernel"):
        SSHController(paper_params, kernel=object())  # type: ignore[arg-type]


def test_pure_functions_do_not_modify_their_inputs(paper_params: SSHCParams) -> None:
    state = initial_state(paper_params, np.array([0.3, 0.1]))
    x0, p0, w0 = state.belief.x.copy(), state.belief.P.copy(), state.commands.copy()
    sshc_step(paper_params, state, np.array([0.5, 0.4, -0.3]), np.array([0.2, -0.1]))
    np.testing.assert_array_equal(state.belief.x, x0)
    np.testing.assert_array_equal(state.belief.P, p0)
    np.testing.assert_array_equal(state.commands, w0)


def test_covariance_stays_symmetric_positive_definite(paper_params: SSHCParams) -> None:
    feedback, commands = _inputs(paper_params, 5000, seed=6)
    state = initial_state(paper_params, np.zeros(2))
    for fb, cmd in zip(feedback, commands, strict=True):
        state, _ = sshc_step(paper_params, state, fb, cmd)
    p = state.belief.P
    assert np.max(np.abs(p - p.T)) <= 1e-12 * np.max(np.abs(p))
    assert np.linalg.eigvalsh(p).min() > 0


def test_joseph_update_reduces_uncertainty(paper_params: SSHCParams) -> None:
    prior = predict(paper_params, GaussianState(np.zeros(paper_params.n_state), np.eye(paper_params.n_state)))
    post = update(paper_params, prior, np.zeros(paper_params.n_measurement))
    assert np.trace(post.P) < np.trace(prior.P)


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"q_p": np.eye(3)}, "q_p: expected shape"),
        ({"r_f": -np.eye(3)}, "r_f: not positive definite"),
        ({"r_c": np.array([[1.0, 0.5], [0.0, 1.0]])}, "r_c: not symmetric"),
        ({"q_v": np.full((2, 2), np.nan)}, "q_v: holds non-finite"),
        ({"d_f": -1}, "d_f: must be an integer >= 0"),
        ({"d_c": 2.5}, "d_c: must be an integer >= 0"),
        ({"dt": 0.0}, "dt: must be a finite number > 0"),
        ({"transition": "wrong"}, "transition: must be one of"),
    ],
)
def test_parameters_are_validated_when_built(change: dict, message: str) -> None:
    base = default_params(paper_synergy(), feedback_variance=0.3)
    kwargs = {k: getattr(base, k) for k in ("q_p", "q_v", "r_f", "r_c", "dt", "d_f", "d_c", "transition")}
    kwargs |= change
    with pytest.raises(ValueError, match=message):
        SSHCParams(paper_synergy(), **kwargs)


def test_parameters_are_immutable(paper_params: SSHCParams) -> None:
    with pytest.raises(AttributeError):
        paper_params.d_c = 5  # type: ignore[misc]
    with pytest.raises(ValueError):
        paper_params.F[0, 0] = 2.0


def test_controller_rejects_malformed_inputs(paper_params: SSHCParams) -> None:
    ctl = SSHController(paper_params, features=())
    with pytest.raises(ValueError, match="feedback: expected length 3"):
        ctl.step(np.zeros(4), np.zeros(2))
    with pytest.raises(
        ValueError, match="command: non-finite entries or magnitudes beyond 1e\\+150 at indices \\[1\\]"
    ):
        ctl.step(np.zeros(3), np.array([0.0, np.nan]))
    with pytest.raises(ValueError, match="feedback: expected a 1-D vector"):
        ctl.step(np.zeros((3, 1)), np.zeros(2))


def test_box_constraint_keeps_estimate_and_output_inside_the_control_space(paper_params: SSHCParams) -> None:
    """Commanding past the box edge (opening an open hand) must not wind the estimate up."""
    state = initial_state(paper_params, np.zeros(2))
    open_hand = paper_params.synergy(np.zeros(2))
    for _ in range(200):
        state, _ = sshc_step(paper_params, state, open_hand, np.array([-1.0, 1.0]))
        assert paper_params.synergy.control_box.contains(state.belief.x[:2])
        assert paper_params.synergy.control_box.contains(output_position(paper_params, state.belief.x))
    for _ in range(10):  # the first closing command moves the hand at once: nothing to unwind
        state, _ = sshc_step(paper_params, state, open_hand, np.array([1.0, 0.0]))
    assert output_position(paper_params, state.belief.x)[0] > 0.0
