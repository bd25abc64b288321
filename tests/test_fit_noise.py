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
    assert main(["fit-noise", str(npz), "--write", str(toml)]) == 0
    out = capsys.readouterr().out
    for name in NOISE_NAMES:
        assert f"| {name} |" in out
    config = read_controller_config(toml)
    assert config.filter.q_v > 0.0 and config.filter.r_c > 0.0
    assert main(["fit-noise", str(npz), "--write", str(toml)]) == 2
    err = capsys.readouterr().err.strip()
    assert "exists" in err and len(err.splitlines()) == 1
