"""Fitting the SSHC's noise by the innovation likelihood: recovery on the model's own data, the CLI."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from sshc import default_params, paper_synergy
from sshc.cli.main import main
from sshc.config import read_controller_config
from sshc.diagnostics import NOISE_NAMES, fit_noise, noise_log_likelihood, scaled_noise, simulate_model
from sshc.estimation.model import SSHCParams

HALF_CLOSED = np.array([0.75, -0.35])
#: The template's factors on the truth: the fit starts this far from it.
START = np.log([1.3, 0.8, 1.2, 0.85])


def _truth() -> SSHCParams:
    params = default_params(paper_synergy(), feedback_variance=0.3)
    return dataclasses.replace(params, constrain_to_box=False, clip_output=False)


def test_fit_recovers_the_noise_of_the_model_that_drew_the_data() -> None:
    truth = _truth()
    sim = simulate_model(truth, 1000, seed=21, sessions=2, start_position=HALF_CLOSED)
    template = scaled_noise(truth, START)
    fits = fit_noise(sim.feedback, sim.commands, template, initial_position=HALF_CLOSED, tol=2e-3)
    for fit in fits:
        assert fit.converged
        # The truth is at log-factor -START from the template; the estimate is asymptotically
        # normal around it with the standard errors of the observed information: 4 of them.
        assert np.all(np.abs(fit.log_scale + START) <= 4.0 * fit.log_scale_se)
        # R_f is the best determined: its error is a few per cent at 1000 steps of 3 joints.
        assert abs(fit.variance["r_f"] / 0.3 - 1.0) <= 0.1
        assert set(fit.variance) == set(NOISE_NAMES)


def test_fitting_a_subset_keeps_the_others_fixed_and_the_likelihood_is_deterministic() -> None:
    truth = _truth()
    sim = simulate_model(truth, 300, seed=3, start_position=HALF_CLOSED)
    (fit,) = fit_noise(sim.feedback, sim.commands, truth, fit=("r_f",), initial_position=HALF_CLOSED)
    assert fit.log_scale[[0, 1, 3]].tolist() == [0.0, 0.0, 0.0] and fit.log_scale_se[0] == 0.0
    assert abs(fit.log_scale[2]) <= 4.0 * fit.log_scale_se[2]
    points = np.array([[0.0, 0.0, 0.0, 0.0], [0.1, -0.1, 0.0, 0.2]])
    a = noise_log_likelihood(truth, points, sim.feedback, sim.commands, initial_position=HALF_CLOSED)
    b = noise_log_likelihood(truth, points, sim.feedback, sim.commands, initial_position=HALF_CLOSED)
    assert a.shape == (2, 1) and np.array_equal(a, b)
    with pytest.raises(ValueError, match="fit"):
        fit_noise(sim.feedback, sim.commands, truth, fit=("q_x",))
    with pytest.raises(ValueError, match="log_scale"):
        scaled_noise(truth, [0.0, 0.0])
    paper_transition = dataclasses.replace(truth, transition="paper")
    with pytest.raises(ValueError, match="'shift' transition"):
        fit_noise(sim.feedback, sim.commands, paper_transition, aligned=True)


def test_fit_noise_command_writes_a_configuration_every_command_reads(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    truth = _truth()
    sim = simulate_model(truth, 400, seed=9, start_position=np.zeros(2))
    npz = tmp_path / "session.npz"
    np.savez(npz, feedback=sim.feedback[:, 0], commands=sim.commands[:, 0], dt=0.02)
    toml = tmp_path / "fitted.toml"
    assert main(["fit-noise", str(npz), "--write-config", str(toml)]) == 0
    out = capsys.readouterr().out
    for name in NOISE_NAMES:
        assert f"| {name} |" in out
    config = read_controller_config(toml)
    assert config.filter.q_v > 0.0 and config.filter.r_c > 0.0
    assert isinstance(config.filter.r_f, float) and config.filter.r_f > 0.0
    # the commands that build a controller from the file take its R_f; the studies refuse it
    assert main(["diagnose", str(npz), "--config", str(toml), "--no-plot"]) == 0
    capsys.readouterr()
    assert main(["reproduce", "--config", str(toml), "--out", str(tmp_path / "rep")]) == 2
    err = capsys.readouterr().err.strip()
    assert "filter.r_f" in err and len(err.splitlines()) == 1
    assert main(["fit-noise", str(npz), "--write-config", str(toml)]) == 2
    err = capsys.readouterr().err.strip()
    assert "exists" in err and len(err.splitlines()) == 1


def test_the_batched_exact_likelihood_is_the_filters_own() -> None:
    from sshc.diagnostics import filter_innovations
    from sshc.diagnostics.likelihood import affine_log_likelihood

    truth = _truth()
    # 1500 steps: the covariance settles (to its last bits) within about 800 here, so both
    # phases of the batched pass are compared with the filter.
    sim = simulate_model(truth, 1500, seed=4, sessions=2, start_position=HALF_CLOSED)
    sets = [scaled_noise(truth, START), scaled_noise(truth, -START)]
    general = filter_innovations(
        sets, sim.feedback, sim.commands, initial_position=HALF_CLOSED, commands_once=True
    ).log_likelihood.reshape(2, 2)
    start = np.tile(HALF_CLOSED, (2, 1))
    batched = affine_log_likelihood(sets, sim.feedback, sim.commands, start)
    # Rounding only: the sum of 1500 steps of 5 rows agrees to a few units of its last digit.
    np.testing.assert_allclose(batched, general, rtol=1e-12)
    # each set on one session of its own: the same numbers as in the full table
    paired = affine_log_likelihood(sets, sim.feedback, sim.commands, start, sessions=np.array([1, 0]))
    np.testing.assert_allclose(paired[:, 0], [general[0, 1], general[1, 0]], rtol=1e-12)
    # the likelihood a fit uses takes the batched pass; with a missing sample, the filter's own
    points = np.stack([START, -START]) - START
    via_fit = noise_log_likelihood(sets[0], points, sim.feedback, sim.commands, initial_position=HALF_CLOSED)
    np.testing.assert_allclose(via_fit, general, rtol=1e-12)
    holed, cmd = sim.feedback[:200].copy(), sim.commands[:200]
    holed[7, 0, 1] = np.nan
    missing = noise_log_likelihood(sets[0], points, holed, cmd, initial_position=HALF_CLOSED)
    reference = filter_innovations(
        sets, holed, cmd, initial_position=HALF_CLOSED, commands_once=True, keep_standardised=False
    ).log_likelihood.reshape(2, 2)
    np.testing.assert_allclose(missing, reference, rtol=1e-12)
    with pytest.raises(ValueError, match="affine map"):
        affine_log_likelihood(sets, holed, cmd, start)


def test_each_session_fitted_on_its_own_is_its_own_maximum() -> None:
    truth = _truth()
    sim = simulate_model(truth, 300, seed=12, sessions=2, start_position=HALF_CLOSED)
    template = scaled_noise(truth, START)
    kwargs = {"initial_position": HALF_CLOSED, "tol": 2e-3}
    both = fit_noise(sim.feedback, sim.commands, template, separately=True, **kwargs)
    for s, fit in enumerate(both):
        (alone,) = fit_noise(sim.feedback[:, s], sim.commands[:, s], template, **kwargs)
        assert fit.converged and alone.converged and fit.iterations == alone.iterations
        # the same Newton path on the same likelihood (evaluated in another batch: rounding apart)
        np.testing.assert_allclose(fit.log_scale, alone.log_scale, rtol=0, atol=1e-8)
        np.testing.assert_allclose(fit.log_scale_se, alone.log_scale_se, rtol=1e-6)


def test_a_fitted_configuration_loads_back_to_the_fit(tmp_path: Path) -> None:
    from sshc.cli.fit_noise import fitted_config
    from sshc.config import ControllerConfig, FilterSettings, write_controller_config

    per_joint = (0.25, 0.3, 0.4)
    for base in (ControllerConfig(), ControllerConfig(filter=FilterSettings(q_p_scale=2e-4, r_f=per_joint))):
        g = paper_synergy()
        template = dataclasses.replace(
            base.params(g, feedback_variance=0.3), constrain_to_box=False, clip_output=False
        )
        sim = simulate_model(scaled_noise(template, -START), 400, seed=5, start_position=HALF_CLOSED)
        (fit,) = fit_noise(sim.feedback, sim.commands, template, initial_position=HALF_CLOSED, max_iter=3)
        path = tmp_path / "fitted.toml"
        write_controller_config(fitted_config(base, template, fit), path)
        loaded = read_controller_config(path)
        assert isinstance(loaded.filter.r_f, tuple) == (base.filter.r_f is not None)
        # the command's feedback variance is not used once the file has r_f
        params = loaded.params(g, feedback_variance=123.0)
        for name in ("q_v", "r_f", "r_c"):  # written as the fit's variances: exactly
            np.testing.assert_array_equal(getattr(params, name), getattr(fit.params, name))
        # Q_p through q_p_scale relative to R_f: the same matrix to rounding
        np.testing.assert_allclose(params.q_p, fit.params.q_p, rtol=1e-13, atol=0)


def test_a_start_estimated_from_the_first_feedback_needs_the_wide_prior() -> None:
    from sshc.cli.diagnose import START_VARIANCE, _first_position

    truth = _truth()
    sim = simulate_model(truth, 1200, seed=7, start_position=HALF_CLOSED)
    fb, cmd = sim.feedback[:, 0], sim.commands[:, 0]
    (known,) = fit_noise(fb, cmd, truth, initial_position=HALF_CLOSED)
    guess = _first_position(truth, fb)  # one noisy row: off by about a noise sd
    (wide,) = fit_noise(fb, cmd, truth, initial_position=guess, initial_variance=START_VARIANCE)
    # the prior's information is a few samples' worth: the estimates agree well within an SE
    assert np.all(np.abs(wide.log_scale - known.log_scale) <= known.log_scale_se)
