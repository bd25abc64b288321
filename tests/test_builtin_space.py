"""The built-in MPL space and the data folder: a fresh install with no data runs the MPL commands."""

from __future__ import annotations

import argparse
import json
from functools import partial
from pathlib import Path

import numpy as np
import pytest

from sshc.cli.data import DATA_ENV, resolve_synergy_file
from sshc.cli.main import main
from sshc.synergy.builtin import BUILTIN_POSTURES_DEG, builtin_roc_synergy, builtin_roc_tables
from sshc.synergy.mpl import MPL_HAND_LIMITS_DEG

DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data"


def test_builtin_postures_lie_inside_the_mpl_limits_and_share_the_open_posture() -> None:
    lo, hi = np.array(MPL_HAND_LIMITS_DEG).T
    for name, posture in BUILTIN_POSTURES_DEG.items():
        assert np.all((lo <= posture) & (np.array(posture) <= hi)), name
    tables = builtin_roc_tables()
    assert list(tables) == ["Power Grasp", "Tip Grasp", "Middle"]
    opens = [t.angles[0] for t in tables.values()]
    assert all(np.array_equal(opens[0], o) for o in opens)
    g = builtin_roc_synergy()
    assert np.allclose(g(np.zeros(2)), np.radians(BUILTIN_POSTURES_DEG["open"]))
    assert np.allclose(g(np.array([1.0, 0.0])), np.radians(BUILTIN_POSTURES_DEG["power"]))


def _args(**kw: object) -> argparse.Namespace:
    return argparse.Namespace(**({"file": None, "data": None} | kw))


def test_the_data_folder_comes_from_the_option_then_the_environment(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    (tmp_path / "mpl_gen3_roc.xml").write_text("<roc_tables/>")
    monkeypatch.setenv(DATA_ENV, str(tmp_path))
    assert resolve_synergy_file(_args(), "mpl", "sshc x") == tmp_path / "mpl_gen3_roc.xml"
    empty = tmp_path / "empty"
    empty.mkdir()
    monkeypatch.setenv(DATA_ENV, str(empty))
    assert resolve_synergy_file(_args(), "mpl", "sshc x") is None  # the built-in space, said on stderr
    assert "built-in MPL space" in capsys.readouterr().err
    with pytest.raises(ValueError, match="MiniVIE"):
        resolve_synergy_file(_args(data=empty), "mpl", "sshc x")  # asked for explicitly: an error
    assert resolve_synergy_file(_args(file=Path("builtin")), "mpl", "sshc x") is None


@pytest.fixture
def fresh(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """No data anywhere: SSHC_DATA names an empty folder and ../shared/data does not exist."""
    empty = tmp_path / "data"
    empty.mkdir()
    work = tmp_path / "work"
    work.mkdir()
    monkeypatch.setenv(DATA_ENV, str(empty))
    monkeypatch.chdir(work)
    return work


@pytest.mark.slow
def test_evaluate_with_no_arguments_runs_without_data(fresh: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import sshc.scenarios.evaluate as evaluate

    small = partial(evaluate.EvaluateConfig, release_hold_times=(0.5,), hold_duration=1.0)
    monkeypatch.setattr(evaluate, "EvaluateConfig", small)
    assert main(["evaluate", "--trials", "1"]) == 0
    data = json.loads((fresh / "sshc-evaluate" / "metrics.json").read_text())
    assert data["config"]["file"] == "builtin" and data["config"]["task"].startswith("mpl builtin:")
    assert data["provenance"]["command"].startswith("sshc")


def test_faults_on_the_mpl_hand_runs_without_data(fresh: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import sshc.scenarios.fault_study as fault_study

    small = partial(
        fault_study.FaultConfig, faults=("spikes_1pct",), hold_duration=1.0, controllers=("sshc",)
    )
    monkeypatch.setattr(fault_study, "FaultConfig", small)
    assert main(["faults", "--hand", "mpl", "--trials", "1", "--out", "f"]) == 0
    assert json.loads((fresh / "f" / "faults.json").read_text())["config"]["file"] == "builtin"


def test_sim_on_the_mpl_hand_runs_without_data(fresh: Path) -> None:
    pytest.importorskip("mujoco")
    args = ["sim", "--hand", "mpl", "--scenario", "push_off", "--controller", "sshc", "--no-render"]
    assert main([*args, "--time-scale", "0.3", "--out", "s"]) == 0
    data = json.loads((fresh / "s" / "metrics.json").read_text())
    assert data["config"]["roc_file"] == "builtin"
    assert "return_time_s" in data["scenarios"]["push_off"]["sshc"]
