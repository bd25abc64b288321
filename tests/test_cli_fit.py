"""``sshc synergy fit``: what it refuses to read, what it refuses to write, and that what it writes
reads back (``synergy show`` on a nonlinear ``.npz`` map)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from sshc.cli.main import main
from sshc.synergy.eigengrasp import read_eigengrasps


def _postures(tmp_path: Path, rows: np.ndarray | None = None, header: str = "") -> Path:
    if rows is None:
        t = np.linspace(0.0, 1.0, 12)
        rows = np.column_stack([t, 0.5 * t, np.sin(t)])
    path = tmp_path / "postures.csv"
    path.write_text(header + "\n".join(",".join(repr(float(v)) for v in r) for r in rows) + "\n")
    return path


def _fails(args: list[str], capsys: pytest.CaptureFixture[str], *parts: str) -> None:
    assert main(args) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "Traceback" not in err
    for part in parts:
        assert part in err


def test_an_over_long_cell_is_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "big.csv"
    path.write_text("1,2\n" + "3," + "4" * 200_000 + "\n")
    out = tmp_path / "fit.xml"
    _fails(["synergy", "fit", str(path), "--dims", "1", "--out", str(out)], capsys, "big.csv, line 2")
    assert not out.exists()


def test_a_typo_in_the_first_row_is_an_error_not_a_header(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = _postures(tmp_path, header="0.1,0.2x,0.3\n")
    out = tmp_path / "fit.xml"
    _fails(
        ["synergy", "fit", str(path), "--dims", "1", "--out", str(out)], capsys, "line 1, column 2", "'0.2x'"
    )
    named = _postures(tmp_path, header="a,b,c\n")
    assert main(["synergy", "fit", str(named), "--dims", "1", "--out", str(out)]) == 0


@pytest.mark.parametrize(("method", "suffix"), [("pca", ".xml"), ("nonlinear", ".npz")])
def test_data_that_overflows_writes_nothing(
    method: str, suffix: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    rows = np.random.default_rng(1).normal(size=(8, 3)) * 1e300
    out = tmp_path / f"fit{suffix}"
    args = ["synergy", "fit", str(_postures(tmp_path, rows)), "--dims", "1", "--method", method]
    _fails([*args, "--out", str(out)], capsys, "not written")
    assert not out.exists() and not list(tmp_path.glob(".*"))


@pytest.mark.parametrize(
    ("method", "name", "message"),
    [
        ("nonlinear", "fit.xml", "written as .npz"),
        ("pca", "fit.npz", "written as .xml"),
        ("pca", "fit.txt", "unknown suffix '.txt'"),
    ],
)
def test_the_format_follows_the_suffix(
    method: str, name: str, message: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / name
    args = ["synergy", "fit", str(_postures(tmp_path)), "--dims", "1", "--method", method, "--out", str(out)]
    _fails(args, capsys, message)
    assert not out.exists()


def test_a_nonlinear_fit_is_read_by_synergy_show(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "fit.npz"
    path = _postures(tmp_path, header="a,b,c\n")
    assert main(["synergy", "fit", str(path), "--dims", "1", "--method", "nonlinear", "--out", str(out)]) == 0
    capsys.readouterr()
    data = np.load(out)
    middle = 0.5 * (float(data["box_lower"][0]) + float(data["box_upper"][0]))
    assert json.loads(str(data["provenance"]))["package"] == "sshc"
    assert main(["synergy", "show", str(out), "--position", repr(middle), "--json"]) == 0
    shown = json.loads(capsys.readouterr().out)
    assert set(shown["joints"]) == {"a", "b", "c"}


def test_a_pca_fit_carries_its_provenance_and_reads_back(tmp_path: Path) -> None:
    out = tmp_path / "fit.xml"
    assert main(["synergy", "fit", str(_postures(tmp_path)), "--dims", "2", "--out", str(out)]) == 0
    text = out.read_text()
    assert "<!-- sshc " in text and '"git_commit"' in text
    assert read_eigengrasps(out).n_grasps == 2
