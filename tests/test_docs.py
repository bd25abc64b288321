"""The API reference (docs/api) builds from the docstrings with warnings as errors."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

pytest.importorskip("sphinx")
pytest.importorskip("myst_parser")

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs" / "api"


def test_api_reference_builds_without_warnings(tmp_path: Path) -> None:
    # The dummy builder reads every page and runs autodoc (where the warnings come from) without
    # writing HTML; CI's `sphinx-build -W --keep-going -b html docs/api OUT` writes it too.
    done = subprocess.run(
        [
            sys.executable,
            "-m",
            "sphinx",
            "-W",
            "--keep-going",
            "-q",
            "-E",
            "-b",
            "dummy",
            "-d",
            str(tmp_path / "doctrees"),
            str(DOCS),
            str(tmp_path / "out"),
        ],
        capture_output=True,
        text=True,
        timeout=600,
        check=False,
    )
    assert done.returncode == 0, done.stderr[-4000:]


def test_every_public_subpackage_has_a_page() -> None:
    index = (DOCS / "index.rst").read_text()
    for page in (
        "sshc",
        "synergy",
        "plants",
        "controllers",
        "estimation",
        "scenarios",
        "sim",
        "plotting",
        "envs",
        "features",
    ):
        assert (DOCS / f"{page}.rst").is_file() and f"   {page}\n" in index
    for module in sorted((ROOT / "src" / "sshc" / "plants").glob("[!_]*.py")):
        assert f"sshc.plants.{module.stem}" in (DOCS / "plants.rst").read_text()
