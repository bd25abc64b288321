"""``sshc tune``: the chosen point is the best feasible one, the front is Pareto, the file loads."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from sshc.cli.main import main
from sshc.config import read_controller_config
from sshc.tuning.scenarios import default_config
from sshc.tuning.settings import apply_settings

pytest.importorskip("pyarrow")

ARGS = [
    "tune",
    "--hand",
    "paper",
    "--objective",
    "compliance=1,velocity_error=2",
    "--samples",
    "3",
    "--refine",
    "2",
    "--seeds",
    "0-1",
    "--heldout",
    "100-101",
    "--serial",
    "--quiet",
]


@pytest.fixture(scope="module")
def tuned(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("tune")
    assert main([*ARGS, "--constraint", "compliance>=0.3", "--out", str(out)]) == 0
    return out


def test_the_chosen_point_is_the_best_feasible_one_and_the_front_is_pareto(tuned: Path) -> None:
    data = json.loads((tuned / "tune.json").read_text(encoding="utf-8"))
    points = {p["point"]: p for p in data["points"]}
    assert len(points) == 1 + 3 + 2  # the default, the design, the refinement
    default = points[data["default"]]
    assert default["objective"] == pytest.approx(-1.0 + 2.0)  # larger compliance is better: -1
    ok = [p for p in points.values() if p["feasible"]]
    assert all(p["values"]["compliance"] >= 0.3 for p in ok)
    chosen = points[data["chosen"]]
    assert chosen["feasible"] and chosen["objective"] == min(p["objective"] for p in ok)
    for p in ok:  # the front, by the definition
        cost = np.array([-p["values"]["compliance"], p["values"]["velocity_error"]])
        beaten = any(
            np.all(c <= cost) and np.any(c < cost)
            for c in (np.array([-q["values"]["compliance"], q["values"]["velocity_error"]]) for q in ok)
        )
        assert (p["point"] in data["front"]) == (not beaten)
    assert data["heldout"]["seeds"] == [100, 101]
    assert (tuned / "pareto.png").stat().st_size > 0


def test_the_written_configuration_is_the_chosen_point(tuned: Path) -> None:
    data = json.loads((tuned / "tune.json").read_text(encoding="utf-8"))
    chosen = next(p for p in data["points"] if p["point"] == data["chosen"])
    config = read_controller_config(tuned / "tuned.toml")
    assert config == apply_settings(default_config("paper"), chosen["settings"].items())
    assert main(["config", "--check", str(tuned / "tuned.toml")]) == 0


def test_a_rerun_reuses_every_cell(tuned: Path, capsys: pytest.CaptureFixture[str]) -> None:
    before = {p.name: p.stat().st_mtime_ns for p in (tuned / "cells").glob("*.parquet")}
    assert main([*ARGS, "--constraint", "compliance>=0.3", "--out", str(tuned)]) == 0
    assert {p.name: p.stat().st_mtime_ns for p in (tuned / "cells").glob("*.parquet")} == before
    assert "held-out seeds 100-101" in capsys.readouterr().out


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--hand", "robot"], "sshc tune: --hand: unknown hand 'robot'; known: paper, mpl"),
        (["--objective", "speed=1"], "sshc tune: measure 'speed': expected SCENARIO.METRIC"),
        (["--constraint", "compliance=>1"], "sshc tune: constraint 'compliance=>1': expected MEASURE<=X"),
        (["--heldout", "1-3"], "sshc tune: --heldout: shares seeds with --seeds"),
        (["--workers", "2"], "sshc tune: --workers: only for the local Dask cluster"),
        (["--constraint", "compliance>=2"], "sshc tune: no settings point meets compliance>=2"),
    ],
)
def test_errors_are_one_line(
    tuned: Path, extra: list[str], message: str, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main([*ARGS, "--out", str(tuned), *extra]) == 2
    err = capsys.readouterr().err
    assert err.startswith(message) and err.count("\n") == 1
