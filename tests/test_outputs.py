"""Outputs a user can trust: provenance in every file, a run's files as one set, one convention
for values that never happened."""

from __future__ import annotations

import json
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
import pytest
from PIL import Image

from sshc.cli.main import main
from sshc.cli.output import OutputSet, jsonable, provenance
from sshc.cli.tables import format_metrics_table, format_value
from sshc.scenarios.trials import summarise

KEYS = {"package", "version", "git_commit", "command", "utc_time", "python", "numpy"}


def test_provenance_names_the_version_commit_command_and_time() -> None:
    info = provenance()
    assert set(info) == KEYS
    assert info["numpy"] == np.__version__ and info["utc_time"].endswith("+00:00")
    assert info["git_commit"] is None or len(info["git_commit"]) == 40


def test_every_file_of_a_reproduce_run_carries_provenance(tmp_path: Path) -> None:
    out = tmp_path / "run"
    assert main(["reproduce", "--trials", "1", "--out", str(out), "--quiet"]) == 0
    names = sorted(p.name for p in out.iterdir())
    assert names == ["fig5.png", "frontier.png", "metrics.json", "reproduce.manifest.json"]
    for name in ("metrics.json", "reproduce.manifest.json"):
        info = json.loads((out / name).read_text())["provenance"]
        assert set(info) == KEYS and info["command"] == f"sshc reproduce --trials 1 --out {out} --quiet"
    for name in ("fig5.png", "frontier.png"):
        with Image.open(out / name) as image:
            assert set(json.loads(image.info["Description"])) == KEYS
    manifest = json.loads((out / "reproduce.manifest.json").read_text())
    assert sorted(manifest["files"]) == ["fig5.png", "frontier.png", "metrics.json"]
    metrics = json.loads((out / "metrics.json").read_text())
    for scenario in ("fig5", "release", "along", "off", "hold_noise", "free"):
        entries = [metrics["scenarios"][scenario][c] for c in ("sshc", "integrator", "inverse_feedback")]
        assert all(set(e) == set(entries[0]) for e in entries), scenario  # the same keys everywhere
        assert all(f"{k[:-3]}_missing" in entries[0] for k in entries[0] if k.endswith("_sd"))


def test_a_new_set_replaces_the_old_one_whole(tmp_path: Path) -> None:
    out = tmp_path / "o"
    with OutputSet(out, "sim") as first:
        first.write_json("metrics.json", {"run": 1})
        first.path("a_joints.png").write_bytes(b"1")
        first.commit()
    (out / "notes.txt").write_text("the user's own file")
    with OutputSet(out, "sim") as second:
        second.write_json("metrics.json", {"run": 2})
        second.commit()
    assert sorted(p.name for p in out.iterdir()) == ["metrics.json", "notes.txt", "sim.manifest.json"]
    with OutputSet(out, "sim") as third:
        third.write_json("metrics.json", {"run": 3})
        fig = plt.figure()
        third.save_figure("x.png", fig)
        # not committed: an interrupted run changes nothing
    assert json.loads((out / "metrics.json").read_text())["run"] == 2
    assert not (out / "x.png").exists() and [p.name for p in tmp_path.iterdir()] == ["o"]


def test_never_is_null_in_json_and_never_in_tables() -> None:
    assert jsonable({"a": float("nan"), "b": [np.float64(np.inf), 1.0], "c": np.arange(2)}) == {
        "a": None,
        "b": [None, 1.0],
        "c": [0, 1],
    }
    assert format_value(float("nan"), "return_time_s") == "never"
    assert format_value(None, "first_contact_s_index") == "never"
    assert format_value(float("nan"), "retained_fraction") == "-"
    table = format_metrics_table({"push": {"sshc": {"return_time_s": float("nan"), "return_time_s_sd": 0.0}}})
    assert "never" in table and "nan" not in table


def test_missing_counts_are_always_present() -> None:
    summary = summarise([{"a": 0.2, "b": float("nan")}, {"a": 0.4, "b": float("nan")}])
    assert summary["a_missing"] == 0.0 and summary["b_missing"] == 2.0
    assert np.isnan(summary["b"])


@pytest.mark.parametrize("command", ["reproduce", "evaluate", "faults", "sim", "synergy"])
def test_help_points_at_the_glossary_and_says_how_long(
    command: str, capsys: pytest.CaptureFixture[str]
) -> None:
    with pytest.raises(SystemExit):
        main([command, "--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert "docs/metrics.md" in text
    if command != "synergy":
        assert any(word in text for word in (" s ", " s)", "minute")), text
        assert "--quiet" in text
