"""The ``sshc`` command line."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from sshc.cli.main import main


def test_reproduce_writes_figures_and_metrics(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "run"
    assert (
        main(["reproduce", "--out", str(out), "--trials", "1", "--seed", "3", "--transition", "paper"]) == 0
    )
    for name in ("fig5.png", "frontier.png", "metrics.json"):
        assert (out / name).stat().st_size > 0
    data = json.loads((out / "metrics.json").read_text())
    assert data["config"]["seed"] == 3 and data["config"]["transition"] == "paper"
    assert set(data["scenarios"]) == {"fig5", "release", "along", "off", "hold_noise", "free", "frontier"}
    assert "pinch_index" in data["scenarios"]["fig5"]["sshc"]
    assert not [p for p in out.iterdir() if p.name.startswith(".")], "temporary files left behind"
    printed = capsys.readouterr().out
    assert "[fig5]" in printed and "full_middle_mismatch" in printed


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["reproduce", "--trials", "0"], "--trials: must be >= 1"),
        (["reproduce", "--noise-sd", "nan"], "--noise-sd: must be a finite number > 0"),
        (["reproduce", "--seed", "x"], "--seed: expected a whole number"),
        (["reproduce", "--transition", "other"], "--transition: invalid choice"),
    ],
)
def test_bad_arguments_get_a_clear_error(
    args: list[str], message: str, capsys: pytest.CaptureFixture[str]
) -> None:
    with pytest.raises(SystemExit) as exc:
        main(args)
    assert exc.value.code == 2
    assert message in capsys.readouterr().err


def test_out_that_is_a_file_is_refused(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    target = tmp_path / "file"
    target.write_text("keep me")
    assert main(["reproduce", "--out", str(target), "--trials", "1"]) == 2
    assert target.read_text() == "keep me"
    assert "not a folder" in capsys.readouterr().err


def test_bench_is_registered(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exc:
        main(["bench", "--help"])
    assert exc.value.code == 0
    assert "--quick" in capsys.readouterr().out
