"""Consistency diagnostics: innovations of the one filter, windowed chi-square bounds, whiteness."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from sshc import SSHController, default_params, paper_hand, paper_synergy
from sshc.cli.main import main
from sshc.diagnostics import chi2_bounds, filter_innovations, nis_consistency, simulate_model, whiteness
from sshc.diagnostics.innovations import step_innovations
from sshc.diagnostics.live import InnovationMonitor, LiveNis
from sshc.diagnostics.sessions import read_session
from sshc.estimation.filter import condition_step, predict_step
from sshc.estimation.kernels import get_kernel
from sshc.estimation.layout import initial_filter_state
from sshc.estimation.model import SSHCParams
from sshc.estimation.plan import filter_plan
from sshc.scenarios import paper
from sshc.scenarios.simulate import simulate

HALF_CLOSED = np.array([0.75, -0.35])


def _model() -> SSHCParams:
    params = default_params(paper_synergy(), feedback_variance=0.3)
    return dataclasses.replace(params, constrain_to_box=False, clip_output=False)


def test_nis_of_the_filter_on_its_own_model_averages_its_degrees_of_freedom() -> None:
    params = _model()
    steps, sessions = 800, 4
    sim = simulate_model(params, steps, seed=11, sessions=sessions, start_position=HALF_CLOSED)
    rec = filter_innovations(
        params, sim.feedback, sim.commands, initial_position=HALF_CLOSED, commands_once=True
    )
    assert (rec.dof_feedback == 3).all() and (rec.dof_commands == 2).all()
    for nis, dof in ((rec.nis_feedback, rec.dof_feedback), (rec.nis_commands, rec.dof_commands)):
        # Independent chi-square steps: summed NIS over summed dof has sd sqrt(2 / summed dof).
        total = dof.sum()
        assert abs(nis.sum() / total - 1.0) <= 4.0 * np.sqrt(2.0 / total)
    total = (rec.dof_feedback + rec.dof_commands).sum()
    assert abs(rec.nis.sum() / total - 1.0) <= 4.0 * np.sqrt(2.0 / total)
    # The standardised innovations are white: lag-1 autocorrelation inside 4 / sqrt(n) per channel.
    assert rec.standardised is not None
    white = whiteness(rec.standardised[:, 0, :3], max_lag=10)
    assert np.all(np.abs(white.autocorrelation) <= 4.0 / np.sqrt(white.n))


def test_feedback_nis_is_the_kernels_own_with_missing_rows() -> None:
    params = _model()
    plan = filter_plan(params)
    rng = np.random.default_rng(5)
    for kernel_name in ("structured", "reference"):
        kernel = get_kernel(kernel_name)
        state = initial_filter_state(plan, np.tile(HALF_CLOSED, (3, 1)))
        for _ in range(5):
            fb = rng.normal(size=(3, 3))
            valid = np.ones((3, 3), dtype=bool)
            valid[1, 2] = valid[2, :2] = False
            predicted = predict_step(kernel, plan, state, rng.normal(size=(3, 2)))
            predicted, posterior = condition_step(kernel, plan, predicted, np.where(valid, fb, 0.0), valid)
            step = step_innovations(plan, predicted, np.where(valid, fb, 0.0), valid)
            np.testing.assert_allclose(step.nis_feedback, posterior.feedback_nis, rtol=1e-9, atol=1e-12)
            np.testing.assert_array_equal(step.dof_feedback, [3, 2, 1])
            assert np.isnan(step.standardised[1, 2]) and np.isfinite(step.standardised[0]).all()
            # the blocks alone (a live monitor's) are the same numbers, bit for bit
            lean = step_innovations(plan, predicted, np.where(valid, fb, 0.0), valid, totals=False)
            for name in ("nis_feedback", "nis_commands", "dof_feedback", "dof_commands"):
                np.testing.assert_array_equal(getattr(lean, name), getattr(step, name))
            assert np.isnan(lean.nis).all() and np.isnan(lean.log_det).all()
            state = state._replace(
                x=posterior.x,
                P=posterior.P,
                commands=predicted.state.commands,
                group=predicted.state.group,
                group_param=predicted.state.group_param,
            )


def test_window_bounds_hold_the_nominal_fraction_of_chi_square_draws() -> None:
    rng = np.random.default_rng(2)
    t, window, alpha = 20000, 10, 0.05
    dof = rng.integers(1, 4, size=t)  # a changing number of rows per step
    nis = rng.chisquare(dof)
    c = nis_consistency(nis, dof, window, alpha)
    n_eff = t // window  # overlapping windows: at most this many independent ones
    assert abs((1.0 - c.fraction_inside) - alpha) <= 4.0 * np.sqrt(alpha * (1 - alpha) / n_eff)
    assert abs(c.mean_ratio - 1.0) <= 4.0 * np.sqrt(2.0 / dof.sum())
    lo, hi = chi2_bounds(np.array([0, 3]))
    assert lo[0] == hi[0] == 0.0 and lo[1] < 3.0 < hi[1]
    with pytest.raises(ValueError, match="window"):
        nis_consistency(nis[:5], dof[:5], 10)
    with pytest.raises(ValueError, match="alpha"):
        chi2_bounds(3, 1.5)


def test_whiteness_tells_white_noise_from_an_ar1_series() -> None:
    rng = np.random.default_rng(4)
    n = 5000
    white = whiteness(rng.normal(size=(n, 2)), max_lag=10)
    assert white.p_value.min() > 1e-4  # two white channels: a p-value this small has odds 2e-4
    ar = np.zeros(n)
    noise = rng.normal(size=n)
    for k in range(1, n):
        ar[k] = 0.5 * ar[k - 1] + noise[k]
    red = whiteness(ar, max_lag=5)
    assert abs(red.autocorrelation[0, 0] - 0.5) <= 4.0 / np.sqrt(n)
    assert red.p_value[0] < 1e-10


def _monitored(scenario: paper.Scenario, slot_object: bool) -> tuple[np.ndarray, np.ndarray]:  # type: ignore[name-defined]
    monitor = InnovationMonitor(SSHController(default_params(paper_synergy(), feedback_variance=0.3)))
    simulate(monitor, paper_hand(slot_object=slot_object), scenario, seed=0)
    rec = monitor.record()
    return rec.nis_feedback[:, 0], rec.dof_feedback[:, 0]


def test_the_default_controller_is_consistent_in_free_motion_and_flags_a_push() -> None:
    nis, dof = _monitored(paper.free(), False)
    # In free motion the model holds: mean NIS / dof within 4 sd of 1 (sd sqrt(2 / total dof)).
    c = nis_consistency(nis, dof, 25)
    assert abs(c.mean_ratio - 1.0) <= 4.0 * np.sqrt(2.0 / dof.sum())
    scenario = paper.off(paper_synergy())
    nis, dof = _monitored(scenario, False)
    c = nis_consistency(nis, dof, 25)
    t = scenario.time
    push = scenario.pushes[0]
    flagged = t[c.above]
    assert flagged.size and flagged.min() >= push.start and flagged.min() <= push.stop
    assert not c.above[t < push.start].any()


def test_live_window_agrees_with_the_offline_one() -> None:
    rng = np.random.default_rng(8)
    params = _model()
    sim = simulate_model(params, 60, seed=3, start_position=HALF_CLOSED)
    rec = filter_innovations(params, sim.feedback, sim.commands, initial_position=HALF_CLOSED)
    live = LiveNis(window=20)
    for k in range(60):
        live.update(step_from(rec, k))
    c = nis_consistency(rec.nis_feedback[:, 0], rec.dof_feedback[:, 0], 20)
    nis, dof, flag = live.block("feedback")
    assert nis == pytest.approx(c.window_nis[-1], rel=1e-12) and dof == c.window_dof[-1]
    assert flag == ("HIGH" if c.above[-1] else "LOW" if c.below[-1] else "ok")
    assert live.status.startswith("nis f ")
    del rng


def step_from(rec, k):  # type: ignore[no-untyped-def]
    from sshc.diagnostics.innovations import StepInnovations

    return StepInnovations(
        rec.standardised[k],
        rec.nis_feedback[k],
        rec.nis_commands[k],
        rec.nis[k],
        rec.dof_feedback[k],
        rec.dof_commands[k],
        rec.log_det[k],
    )


def _session_npz(path: Path) -> Path:
    controller = SSHController(default_params(paper_synergy(), feedback_variance=0.3))
    traj = simulate(controller, paper_hand(slot_object=False), paper.free(), seed=1)
    np.savez(path, feedback=traj.feedback, commands=traj.commands, dt=0.02)
    return path


def test_diagnose_prints_the_table_and_writes_the_figure(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    npz = _session_npz(tmp_path / "free.npz")
    assert main(["diagnose", str(npz), "--plot", str(tmp_path / "nis.png")]) == 0
    out = capsys.readouterr().out
    assert "| feedback |" in out and "| commands |" in out and "whiteness" in out
    assert (tmp_path / "nis.png").stat().st_size > 0


def test_diagnose_and_fit_noise_give_one_line_errors(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    npz = _session_npz(tmp_path / "free.npz")
    bad = tmp_path / "bad.npz"
    np.savez(bad, feedback=np.zeros((10, 3)))
    cases = [
        (["diagnose", str(tmp_path / "missing.npz")], "missing.npz: cannot read"),
        (["diagnose", str(bad)], "no array 'commands'"),
        (["diagnose", str(npz), "--hand", "mpl"], "the mpl hand has 20"),
        (["fit-noise", str(bad)], "no array 'commands'"),
        (["diagnose", str(tmp_path / "x.csv")], "x.csv: cannot read"),
        (["diagnose", str(npz), "--plot", str(tmp_path / "no" / "a.png")], "is not a folder"),
        (["fit-noise", str(npz), "--write", str(tmp_path / "no" / "a.toml")], "is not a folder"),
    ]
    for argv, message in cases:
        assert main(argv) == 2
        err = capsys.readouterr().err.strip()
        assert message in err and len(err.splitlines()) == 1, err


def test_a_runtime_recording_reads_as_a_session(tmp_path: Path) -> None:
    from sshc.runtime.recording import DIAGNOSTICS, Recorder

    path = tmp_path / "session.csv"
    rec = Recorder(path, {"hand": "paper"}, 2, 3)
    for k in range(4):
        rec.write(
            [k, 0.02 * k, 0.0, 0.0, 0.0],
            np.array([0.1, float("nan")]),
            np.full(3, 0.5 * k),
            np.zeros(3),
            np.zeros(2),
            [0.0] * len(DIAGNOSTICS),
        )
    rec.close({})
    session = read_session(path)
    assert session.feedback.shape == (4, 3) and session.commands.shape == (4, 2)
    assert np.isnan(session.commands[:, 1]).all() and session.dt == pytest.approx(0.02)


def test_the_runtime_status_line_reports_a_monitors_live_window() -> None:
    from runtime_helpers import Sink, config
    from sshc.runtime.config import build_controller, build_synergy
    from sshc.runtime.links import VmplLink
    from sshc.runtime.loop import Runtime, status_line
    from sshc.runtime.sources import ScriptedSource

    sink = Sink()
    c = config()
    g = build_synergy(c)
    live = LiveNis(window=10)
    monitor = InnovationMonitor(build_controller(c, g), live=live, keep=False)
    link = VmplLink(sink.address, ("127.0.0.1", 0))
    rt = Runtime(monitor, ScriptedSource(np.full((30, 1), 0.5)), link, rate_hz=50.0)
    for _ in range(20):
        rt.tick()
    line = status_line(rt)
    rt.shutdown()
    sink.close()
    assert line.endswith(live.status) and " | nis f " in line
    with pytest.raises(ValueError, match="no steps kept"):
        monitor.record()


def test_diagnose_takes_a_runtime_recordings_own_model_and_live_nis(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from runtime_helpers import config
    from sshc.runtime.session import build_session

    path = tmp_path / "s.csv"
    rt = build_session(config(link__kind="kinematic", loop__rate_hz=1000.0, recording__path=str(path)))
    rt.run(max_ticks=60)
    rt.shutdown()
    assert main(["diagnose", str(path), "--no-plot", "--window", "10"]) == 0
    out = capsys.readouterr().out
    assert "as run (the controller's own NIS" in out and "| feedback |" in out
    # the paper's hand does not fit the runtime's 20-joint map: a one-line error naming the option
    assert main(["diagnose", str(path), "--hand", "paper", "--no-plot"]) == 2
    err = capsys.readouterr().err.strip()
    assert "--hand?" in err and len(err.splitlines()) == 1
