"""Fault injection on the paper's hand: the injectors, and what the fault-tolerant SSHC shows.

All claims are measured at the project's default SSHC (noise sd sqrt(0.3)) on every trial.
"""

from __future__ import annotations

import json
from functools import partial
from pathlib import Path

import numpy as np
import pytest

from sshc.cli.main import main
from sshc.plants.kinematic import paper_hand
from sshc.scenarios import fault_study, paper
from sshc.scenarios.fault_study import FaultConfig, run_fault_rows
from sshc.scenarios.fault_tasks import paper_fault_task
from sshc.scenarios.faults import (
    FAULTS,
    CommandGlitches,
    CommandStop,
    DeadJoint,
    FaultyPlant,
    NaNRegion,
    NaNRegionSynergy,
    Spikes,
    inject_commands,
)
from sshc.synergy.linear import paper_synergy

GRASP = (
    "pinch_middle",
    "pinch_index",
    "pinch_thumb",
    "full_middle",
    "full_index",
    "full_thumb",
    "hold_mismatch",
    "full_middle_mismatch",
    "reopen_error",
)


@pytest.fixture(scope="module")
def rows() -> dict:
    return run_fault_rows(paper_fault_task(), FaultConfig(seed=0, trials=3, controllers=("sshc",)))[0]


def test_no_nonfinite_or_out_of_limit_output_under_any_fault(rows: dict) -> None:
    assert set(rows) == {f.name for f in FAULTS}
    for fault, per in rows.items():
        for row in per["sshc"]:
            assert row["crashed"] == 0, fault
            assert row["nonfinite_outputs"] == 0 and row["limit_violations"] == 0, fault
            assert (row["estimator_faults"] == 0 and row["injected"] > 0) or fault == "g_nan_region", fault


@pytest.mark.parametrize("fault", ["spikes_1pct", "dropout_30pct"])
def test_grasp_metrics_stay_within_005_of_the_clean_run(rows: dict, fault: str) -> None:
    for row in rows[fault]["sshc"]:
        changes = {k: row[f"{k}_change"] for k in GRASP}
        assert max(abs(v) for v in changes.values()) <= 0.05, changes


def test_spikes_are_gated_and_barely_change_the_drift(rows: dict) -> None:
    for row in rows["spikes_1pct"]["sshc"]:
        assert abs(row["drift_rms_change"]) < 0.2 * row["drift_rms_clean"]
        # A spike is a one-sample jump: left out before the gate (and the restarts) see it.
        assert row["jumps_rejected"] + row["joints_gated"] >= 0.9 * row["injected"]


def test_hand_holds_still_after_the_command_stream_stops(rows: dict) -> None:
    for row in rows["command_stop_1s"]["sshc"]:
        assert row["motion_after_command_loss"] < 0.02
        assert row["watchdog_trips"] >= 2 and row["hold_steps"] > 0


def test_g_faults_are_reported(rows: dict) -> None:
    for row in rows["g_nan_region"]["sshc"]:
        assert row["output_faults"] > 0 and row["model_faults"] > 0


def test_injectors_are_deterministic_and_leave_the_true_hand_alone() -> None:
    def run(fault: object, seed: int) -> tuple[np.ndarray, np.ndarray, int]:
        plant = FaultyPlant(paper_hand(), fault, [seed])  # type: ignore[arg-type]
        reads = [plant.reset(seed=1)]
        actual = []
        for _ in range(200):
            reads.append(plant.step(np.array([1.0, 1.0, -1.0])))
            actual.append(plant.actual)
        return np.array(reads), np.array(actual), plant.injected

    a, actual, injected = run(Spikes(0.05, 5.0), 3)
    b, _, _ = run(Spikes(0.05, 5.0), 3)
    np.testing.assert_array_equal(a, b)
    assert 0 < injected < 40
    _, clean_actual, _ = run(DeadJoint(1, 0.0, 0.0), 3)
    np.testing.assert_array_equal(actual, clean_actual)
    dead, _, count = run(DeadJoint(1, 1.0, 2.0), 3)
    assert count == 100 and np.isnan(dead[50:150, 1]).all() and np.isfinite(dead[:, [0, 2]]).all()


def test_command_faults_and_the_nan_region() -> None:
    scenario = paper.fig5()
    stopped, count = inject_commands(scenario, CommandStop(1.0, 1.0), np.random.default_rng(0))
    assert (
        count == 100 and np.isnan(stopped.commands[50:100]).all() and np.isfinite(stopped.commands[:50]).all()
    )
    glitched, count = inject_commands(scenario, CommandGlitches(0.05), np.random.default_rng(0))
    assert count == int((glitched.commands != scenario.commands).sum()) > 0
    g = NaNRegionSynergy(paper_synergy(), NaNRegion((0.35, -np.inf), (0.45, np.inf)))
    assert np.isnan(g(np.array([0.4, -0.1]))).all() and np.isfinite(g(np.array([0.5, -0.1]))).all()


def test_cli_writes_faults_json_and_figures(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    small = partial(
        FaultConfig, faults=("spikes_1pct", "command_stop_1s"), controllers=("sshc", "filter_alone")
    )
    monkeypatch.setattr(fault_study, "FaultConfig", small)
    assert main(["faults", "--out", str(tmp_path), "--trials", "1", "--seed", "2"]) == 0
    data = json.loads((tmp_path / "faults.json").read_text())
    assert set(data["faults"]) == {"spikes_1pct", "command_stop_1s"}
    assert data["faults"]["spikes_1pct"]["sshc"]["nonfinite_outputs"] == 0
    assert data["faults"]["command_stop_1s"]["filter_alone"]["crashed"] == 1
    assert (tmp_path / "faults_spikes.png").stat().st_size > 0 and (tmp_path / "faults_commands.png").exists()
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]
    printed = capsys.readouterr().out
    assert "[spikes_1pct]" in printed and "motion_after_command_loss" in printed
