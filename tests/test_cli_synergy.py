"""``sshc synergy`` and ``sshc evaluate`` end to end on the shared data."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from sshc.cli.main import main
from sshc.synergy.eigengrasp import read_eigengrasps
from sshc.synergy.files import load_synergy

DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data"
ROC = DATA / "mpl_gen3_roc.xml"
EIGEN = DATA / "graspit_human_eigen_cgdb.xml"


@pytest.fixture(autouse=True)
def _needs_data() -> None:
    if not DATA.is_dir():
        pytest.skip("shared data folder missing")


def _error(capsys: pytest.CaptureFixture[str]) -> str:
    err = capsys.readouterr().err.strip()
    assert "\n" not in err, "errors are one line"
    return err


def test_show_roc_table_as_json(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["synergy", "show", str(ROC), "--table", "Power Grasp", "--position", "0.5", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    expected = load_synergy(ROC, table="Power Grasp")(np.array([0.5]))
    np.testing.assert_allclose(list(doc["joints"].values()), expected, atol=1e-12)
    assert list(doc["joints"])[1] == "INDEX_MCP"


def test_show_superposed_tables_and_eigengrasps(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["synergy", "show", str(ROC), "--table", "Power Grasp,Tip Grasp", "--position", "1,0"]) == 0
    assert "outside joint limits" in capsys.readouterr().out
    assert main(["synergy", "show", str(EIGEN), "--dims", "2", "--position", "0.5,-0.5", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert len(doc["joints"]) == 20 and doc["position"] == [0.5, -0.5]


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--table", "Power Grasp", "--position", "0.5,0.5"], "2 values, the map has M=1"),
        (["--table", "Power Grasp", "--position", "x"], "entry 1 'x' is not a number"),
        (["--table", "Power Grasp", "--position", "1.5"], "outside the control box"),
        (["--table", "No Such", "--position", "0.5"], "no ROC table named"),
        (["--dims", "2", "--position", "0.5"], "dims applies to eigengrasp files"),
    ],
)
def test_show_errors_name_the_place(
    args: list[str], message: str, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["synergy", "show", str(ROC), *args]) == 2
    err = _error(capsys)
    assert message in err and err.startswith("sshc synergy show:")


def test_malformed_roc_file_names_table_and_waypoint(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    text = ROC.read_text().replace('index="0.333"', 'index="0.000"', 1)
    bad = tmp_path / "bad.xml"
    bad.write_text(text)
    out = tmp_path / "plot.png"
    assert main(["synergy", "plot", str(bad), "--table", "Tip Grasp", "--out", str(out)]) == 2
    err = _error(capsys)
    assert str(bad) in err and "waypoint" in err and "table" in err
    assert not out.exists()


def test_plot_writes_a_png_for_both_kinds(tmp_path: Path) -> None:
    roc_png, eigen_png = tmp_path / "roc.png", tmp_path / "eigen.png"
    assert main(["synergy", "plot", str(ROC), "--table", "Power Grasp", "--out", str(roc_png)]) == 0
    assert main(["synergy", "plot", str(EIGEN), "--out", str(eigen_png)]) == 0
    for png in (roc_png, eigen_png):
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def _postures(tmp_path: Path) -> Path:
    g = load_synergy(ROC, table=["Power Grasp", "Tip Grasp"])
    rng = np.random.default_rng(0)
    q = g.evaluate_batch(rng.uniform(0, 1, (60, 2)))
    path = tmp_path / "postures.csv"
    lines = [",".join(g.joint_names)] + [",".join(repr(float(v)) for v in row) for row in q]
    path.write_text("\n".join(lines) + "\n")
    return path


def test_fit_pca_and_nonlinear(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    csv_path = _postures(tmp_path)
    xml = tmp_path / "fit.xml"
    assert main(["synergy", "fit", str(csv_path), "--dims", "2", "--out", str(xml)]) == 0
    eg = read_eigengrasps(xml)
    assert eg.n_grasps == 2 and eg.n_dims == 20
    npz = tmp_path / "fit.npz"
    assert (
        main(["synergy", "fit", str(csv_path), "--dims", "2", "--method", "nonlinear", "--out", str(npz)])
        == 0
    )
    with np.load(npz) as arrays:
        assert arrays["w3"].shape[0] == 2 and arrays["mean"].shape == (20,)
    assert "wrote" in capsys.readouterr().out


def test_fit_rejects_a_bad_csv_and_writes_nothing(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bad = tmp_path / "bad.csv"
    bad.write_text("a,b\n1,2\n3,oops\n")
    out = tmp_path / "fit.xml"
    assert main(["synergy", "fit", str(bad), "--dims", "1", "--out", str(out)]) == 2
    assert "line 3, column 2" in _error(capsys)
    assert not out.exists()


def test_evaluate_writes_metrics_and_figure(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "run"
    args = ["evaluate", "--hand", "human20", "--synergy", "eigen:2", "--data", str(DATA)]
    assert main([*args, "--trials", "1", "--seed", "4", "--out", str(out)]) == 0
    data = json.loads((out / "metrics.json").read_text())
    assert data["config"]["seed"] == 4 and data["config"]["n_joints"] == 20
    assert data["scenarios"]["grasp"]["sshc"]["stopped_mismatch"] >= 0.0
    assert (out / "grasp.png").stat().st_size > 0
    assert not [p for p in out.iterdir() if p.name.startswith(".")]
    assert "[grasp]" in capsys.readouterr().out


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--hand", "mpl", "--synergy", "eigen:2"], "takes 'roc:' specs"),
        (["--hand", "mpl", "--synergy", "roc:Nope"], "no ROC table named"),
        (["--hand", "human20", "--synergy", "eigen:9"], "more eigengrasps than the file's 6"),
    ],
)
def test_evaluate_errors_write_nothing(
    args: list[str], message: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "run"
    assert main(["evaluate", *args, "--data", str(DATA), "--out", str(out)]) == 2
    assert message in _error(capsys)
    assert not out.exists()


def test_evaluate_bad_trials_is_an_argument_error(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exc:
        main(["evaluate", "--hand", "mpl", "--synergy", "roc:Power Grasp", "--trials", "0"])
    assert exc.value.code == 2
    assert "--trials: must be >= 1" in capsys.readouterr().err
