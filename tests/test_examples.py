"""The scripts in examples/ run, small and fast, and write what they promise."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = ROOT / "examples"
DATA = ROOT.parent / "shared" / "data"


def run(script: str, *args: str, env: dict[str, str] | None = None) -> str:
    """Run ``examples/script`` with this tree's package first on the path; its stdout."""
    environ = {k: v for k, v in os.environ.items() if k != "SSHC_DATA"}
    environ["PYTHONPATH"] = os.pathsep.join([str(ROOT / "src"), environ.get("PYTHONPATH", "")])
    environ["MPLBACKEND"] = "Agg"
    environ.update(env or {})
    done = subprocess.run(
        [sys.executable, str(EXAMPLES / script), *args],
        capture_output=True,
        text=True,
        env=environ,
        timeout=300,
        check=False,
    )
    assert done.returncode == 0, done.stderr
    return done.stdout


def is_png(path: Path) -> bool:
    return path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_mpl_roc_grasp_closes_and_reopens(tmp_path: Path) -> None:
    if not (DATA / "mpl_gen3_roc.xml").is_file():
        pytest.skip("shared data folder missing")
    run("mpl_roc_grasp.py", "--seconds", "1", "--out", str(tmp_path), env={"SSHC_DATA": str(DATA)})
    summary = json.loads((tmp_path / "mpl_roc_grasp.json").read_text())
    assert summary["p1_peak"] == pytest.approx(summary["p1_commanded_peak"], abs=0.05)
    assert summary["p2_peak_abs"] < 0.1  # the Tip coordinate, never commanded, stays near 0
    assert summary["p1_final"] < 0.05  # the hand reopened
    assert is_png(tmp_path / "mpl_roc_grasp.png")


def test_mpl_roc_grasp_skips_cleanly_without_data(tmp_path: Path) -> None:
    out = run("mpl_roc_grasp.py", "--data", str(tmp_path / "nothing"), "--out", str(tmp_path / "o"))
    assert out.startswith("skipped:") and "SSHC_DATA" in out
    assert not (tmp_path / "o").exists()


def test_fit_eigengrasps_finds_the_two_synthetic_synergies(tmp_path: Path) -> None:
    run("fit_eigengrasps.py", "--postures", "200", "--out", str(tmp_path))
    summary = json.loads((tmp_path / "fit_eigengrasps.json").read_text())
    assert summary["source"] == "synthetic" and summary["read_back_eigengrasps"] == 2
    assert sum(summary["explained_variance_ratio"]) > 0.95
    assert summary["reconstruction_rmse_rad"] < 0.03  # the noise is 0.02 rad per joint
    assert summary["hand_moved_rad"] > 0.05
    from sshc.synergy.eigengrasp import read_eigengrasps

    eigen = read_eigengrasps(tmp_path / "eigengrasps.xml")
    assert eigen.n_grasps == 2 and np.all(np.isfinite(eigen.origin))


def test_fit_eigengrasps_from_the_roc_tables(tmp_path: Path) -> None:
    if not (DATA / "mpl_gen3_roc.xml").is_file():
        pytest.skip("shared data folder missing")
    run("fit_eigengrasps.py", "--data", str(DATA), "--dims", "3", "--out", str(tmp_path))
    summary = json.loads((tmp_path / "fit_eigengrasps.json").read_text())
    assert summary["source"] == "MPL ROC tables" and len(summary["explained_variance_ratio"]) == 3


def test_mujoco_grasp_touches_the_object_and_writes_a_gif(tmp_path: Path) -> None:
    pytest.importorskip("mujoco")
    run("mujoco_grasp.py", "--seconds", "1.2", "--size", "96", "--out", str(tmp_path))
    summary = json.loads((tmp_path / "mujoco_grasp.json").read_text())
    assert summary["contacts"]["index"]  # the slot object stops the index finger
    if summary["gif"] is not None:
        from PIL import Image

        with Image.open(tmp_path / summary["gif"]) as gif:
            assert gif.format == "GIF" and gif.n_frames >= 5 and gif.size == (96, 72)


def test_fault_study_runs_small_and_writes_one_figure_per_family(tmp_path: Path) -> None:
    run("fault_study.py", "--faults", "blackout_200ms,g_nan_region", "--out", str(tmp_path))
    table = json.loads((tmp_path / "faults.json").read_text())
    assert set(table) == {"blackout_200ms", "g_nan_region"}
    assert table["g_nan_region"]["sshc"]["crashed"] == 0.0
    assert is_png(tmp_path / "faults_dropouts.png") and is_png(tmp_path / "faults_map.png")
