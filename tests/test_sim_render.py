"""Headless rendering and ``sshc sim``: backend choice, snapshots, GIF, the command's outputs.

Rendering tests skip (not fail) where no OpenGL backend works (no EGL / OSMesa libraries).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from sshc.cli.main import main

mujoco = pytest.importorskip("mujoco")

from sshc.sim.render import Renderer, save_gif, select_gl_backend  # noqa: E402

DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data"
ROC = DATA / "mpl_gen3_roc.xml"
needs_data = pytest.mark.skipif(not ROC.is_file(), reason="shared data (mpl_gen3_roc.xml) not available")


@pytest.fixture(scope="module")
def backend() -> str:
    name = select_gl_backend()
    if name is None:
        pytest.skip(
            "no OpenGL backend for MuJoCo (install libegl1 libegl-mesa0 libgl1-mesa-dri or libosmesa6)"
        )
    return name


def test_backend_choice_is_reported_and_stable(backend: str) -> None:
    assert backend in ("egl", "osmesa", "glfw")
    assert select_gl_backend() == backend


def test_a_frame_shows_the_hand_and_a_gif_is_written(backend: str, tmp_path: Path) -> None:
    from sshc.sim.mpl_model import slot_object
    from sshc.sim.plant import MujocoHand

    plant = MujocoHand(objects=(slot_object(),))
    plant.reset(seed=0)
    camera = {"lookat": (0.02, 0.09, 0.33), "distance": 0.3, "azimuth": 300.0, "elevation": -25.0}
    with Renderer(plant.model, backend, width=96, height=72, camera=camera) as r:
        open_frame = r.frame(plant.data.qpos.copy())
        closed = plant.data.qpos.copy()
        closed[:20] = np.clip(0.8, *plant.model.jnt_range[:20].T)
        closed_frame = r.frame(closed)
    assert open_frame.shape == (72, 96, 3) and open_frame.dtype == np.uint8
    assert open_frame.std() > 5  # not a blank image
    assert np.abs(open_frame.astype(int) - closed_frame.astype(int)).mean() > 1
    path = tmp_path / "grasp.gif"
    save_gif(path, [open_frame, closed_frame])
    assert path.read_bytes()[:6] in (b"GIF87a", b"GIF89a")


@needs_data
def test_sim_command_writes_metrics_and_figures_without_rendering(tmp_path: Path) -> None:
    out = tmp_path / "o"
    args = ["sim", "--hand", "mpl", "--scenario", "push_off", "--controller", "sshc"]
    code = main([*args, "--out", str(out), "--roc", str(ROC), "--no-render", "--time-scale", "0.3"])
    assert code == 0
    data = json.loads((out / "metrics.json").read_text())
    assert set(data) == {"provenance", "config", "scenarios"}
    assert "residual_fraction" in data["scenarios"]["push_off"]["sshc"]
    assert data["config"]["real_time_factor"] > 0
    assert (out / "push_off_sshc_joints.png").is_file()


@needs_data
def test_sim_command_writes_snapshots_and_a_gif(
    backend: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "o"
    args = ["sim", "--hand", "mpl", "--scenario", "pinch_full", "--controller", "sshc", "--video"]
    assert main([*args, "--out", str(out), "--roc", str(ROC), "--time-scale", "0.2"]) == 0
    captured = capsys.readouterr()
    assert f"MUJOCO_GL={backend}" in captured.out
    for name in ("start", "pinch", "full"):
        assert (out / f"pinch_full_sshc_{name}.png").is_file()
    assert (out / "pinch_full_sshc.gif").is_file()
    assert json.loads((out / "metrics.json").read_text())["config"]["gl_backend"] == backend


def test_sim_command_rejects_bad_input(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    missing = tmp_path / "none.xml"
    assert (
        main(["sim", "--hand", "mpl", "--scenario", "pull", "--roc", str(missing), "--out", str(tmp_path)])
        == 2
    )
    assert "not found" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["sim", "--hand", "mpl", "--scenario", "nope"])
