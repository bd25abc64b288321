"""Fault injection on the 20-joint MPL hand (ROC Power Grasp + Tip Grasp): what the safe SSHC shows.

Measured on every trial at the evaluation's SSHC tuning (noise sd 0.05 rad); the noise-only hold is
shortened to 4 s here to keep the suite fast (the CLI's study uses 10 s). Spikes are +2 rad.
"""

from __future__ import annotations

import json
from functools import partial
from pathlib import Path

import numpy as np
import pytest

from sshc.cli.main import main
from sshc.scenarios import fault_study
from sshc.scenarios.fault_study import FaultConfig, run_fault_rows
from sshc.scenarios.fault_tasks import HAND_SPIKE_RAD, hand_fault_specs, hand_fault_task
from sshc.scenarios.faults import FAULTS, DeadJoint, NaNRegion, Spikes, StuckSensor
from sshc.scenarios.tasks import HandTask, load_task, parse_synergy_spec

DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data"
SPEC = "roc:Power Grasp,Tip Grasp"
GRASP = ("hold_mismatch", "stopped_mismatch", "free_mismatch", "contact_error", "free_closure")


def _task(spec: str = SPEC) -> HandTask:
    if not DATA.is_dir():
        pytest.skip("shared data folder missing")
    name = "mpl_gen3_roc.xml" if spec.startswith("roc") else "graspit_human_eigen_cgdb.xml"
    return load_task(DATA / name, parse_synergy_spec(spec))


@pytest.fixture(scope="module")
def rows() -> dict:
    config = FaultConfig(seed=0, trials=3, hold_duration=4.0, controllers=("sshc",))
    return run_fault_rows(hand_fault_task(_task()), config)[0]


def test_specs_adapt_every_fault_to_the_hand() -> None:
    task = _task()
    specs = hand_fault_specs(task)
    assert [s.name for s in specs] == [f.name for f in FAULTS]
    by_name = {s.name: s.fault for s in specs}
    assert by_name["spikes_1pct"] == Spikes(0.01, HAND_SPIKE_RAD)
    assert isinstance(by_name["dead_joint_2s"], DeadJoint) and by_name["dead_joint_2s"].joint == 1
    assert isinstance(by_name["stuck_sensor"], StuckSensor)
    region = by_name["g_nan_region"]
    assert isinstance(region, NaNRegion)
    assert region.lower[0] == pytest.approx(0.15) and region.upper[0] == pytest.approx(0.25)
    assert not region.lower[0] <= task.hold_position[0] <= region.upper[0]


def test_no_nonfinite_or_out_of_limit_output_under_any_fault(rows: dict) -> None:
    assert set(rows) == {f.name for f in FAULTS}
    for fault, per in rows.items():
        for row in per["sshc"]:
            assert row["crashed"] == 0, fault
            assert row["nonfinite_outputs"] == 0 and row["limit_violations"] == 0, fault
            assert row["estimator_faults"] == 0, fault
            assert row["injected"] > 0 or fault == "g_nan_region", fault


@pytest.mark.parametrize("fault", ["spikes_1pct", "dropout_30pct"])
def test_grasp_metrics_stay_within_005_rad_of_the_clean_run(rows: dict, fault: str) -> None:
    for row in rows[fault]["sshc"]:
        changes = {k: row[f"{k}_change"] for k in GRASP}
        assert max(abs(v) for v in changes.values()) <= 0.05, changes


def test_spikes_are_gated_and_barely_change_the_drift(rows: dict) -> None:
    for row in rows["spikes_1pct"]["sshc"]:
        assert abs(row["drift_rms_change"]) < 0.2 * row["drift_rms_clean"]
        assert row["jumps_rejected"] + row["joints_gated"] >= row["injected"]


def test_hand_holds_still_after_the_command_stream_stops(rows: dict) -> None:
    for row in rows["command_stop_1s"]["sshc"]:
        assert row["motion_after_command_loss"] < 0.02
        assert row["watchdog_trips"] >= 2 and row["hold_steps"] > 0


def test_g_faults_and_stuck_sensors_are_reported(rows: dict) -> None:
    for row in rows["g_nan_region"]["sshc"]:
        assert row["output_faults"] > 0 and row["model_faults"] > 0
    for row in rows["stuck_sensor"]["sshc"]:
        assert row["stuck_samples"] > 0


def test_human20_hand_never_emits_a_bad_command() -> None:
    task = _task("eigen:2")
    config = FaultConfig(
        seed=1,
        trials=1,
        hold_duration=2.0,
        controllers=("sshc",),
        faults=("spikes_1pct", "g_nan_region"),
    )
    rows = run_fault_rows(hand_fault_task(task), config)[0]
    for fault, per in rows.items():
        row = per["sshc"][0]
        assert row["crashed"] == 0 and row["nonfinite_outputs"] == 0 and row["limit_violations"] == 0, fault


def test_cli_writes_hand_faults_json_and_figures(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    _task()
    small = partial(
        FaultConfig,
        faults=("spikes_1pct", "command_stop_1s"),
        hold_duration=1.0,
        controllers=("sshc", "filter_alone"),
    )
    monkeypatch.setattr(fault_study, "FaultConfig", small)
    args = ["faults", "--hand", "mpl", "--data", str(DATA), "--out", str(tmp_path), "--trials", "1"]
    assert main(args) == 0
    data = json.loads((tmp_path / "faults.json").read_text())
    assert data["config"]["synergy"] == SPEC and data["config"]["noise_sd"] == 0.05
    assert set(data["faults"]) == {"spikes_1pct", "command_stop_1s"}
    assert data["faults"]["spikes_1pct"]["sshc"]["nonfinite_outputs"] == 0
    assert data["faults"]["command_stop_1s"]["filter_alone"]["crashed"] == 1
    assert np.isfinite(data["faults"]["command_stop_1s"]["sshc"]["motion_after_command_loss"])
    assert (tmp_path / "faults_spikes.png").stat().st_size > 0 and (tmp_path / "faults_commands.png").exists()
    printed = capsys.readouterr().out
    assert "[spikes_1pct]" in printed and "stopped_mismatch" in printed


def test_cli_rejects_a_spec_of_the_wrong_hand(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    args = ["faults", "--hand", "mpl", "--synergy", "eigen:2", "--data", str(DATA), "--out", str(tmp_path)]
    assert main(args) == 2
    assert "'roc:'" in capsys.readouterr().err
    assert main(["faults", "--synergy", "eigen:2", "--out", str(tmp_path)]) == 2
