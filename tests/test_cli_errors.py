"""Every command against every class of failure: unwritable output, unreadable input, Ctrl-C, a
closed pipe. Each is one line on stderr with a fixed exit status, checked before any work starts,
and leaves nothing behind."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from sshc.cli.main import EXIT_BROKEN_PIPE, EXIT_INTERRUPTED, main
from sshc.cli.output import OutputSet
from sshc.synergy.eigengrasp import EigenGraspSet, write_eigengrasps

SRC = Path(__file__).resolve().parents[1] / "src"

#: The runner each folder-writing command calls first, by module and name.
RUNNERS = {
    "reproduce": ("sshc.scenarios.reproduce", "run_scenarios"),
    "evaluate": ("sshc.scenarios.evaluate", "run_evaluation"),
    "faults": ("sshc.scenarios.fault_study", "run_faults"),
    "faults-mpl": ("sshc.scenarios.fault_study", "run_faults"),
    "sim": ("sshc.sim.experiments", "run_all"),
}


def _folder_command(name: str, out: Path) -> list[str]:
    return {
        "reproduce": ["reproduce", "--trials", "1"],
        "evaluate": ["evaluate", "--trials", "1", "--file", "builtin"],
        "faults": ["faults", "--trials", "1"],
        "faults-mpl": ["faults", "--hand", "mpl", "--file", "builtin", "--trials", "1"],
        "sim": ["sim", "--hand", "mpl", "--roc", "builtin", "--no-render"],
    }[name] + ["--out", str(out)]


def _eigen_file(tmp_path: Path) -> Path:
    eg = EigenGraspSet(np.zeros(20), 0.1 * np.eye(20)[:2], np.array([2.0, 1.0]), np.array([[-1.0, 1.0]] * 2))
    path = tmp_path / "eg.xml"
    path.write_text(write_eigengrasps(eg))
    return path


def _csv_file(tmp_path: Path) -> Path:
    path = tmp_path / "postures.csv"
    rows = np.random.default_rng(0).normal(size=(6, 3))
    path.write_text("\n".join(",".join(f"{v:.4f}" for v in r) for r in rows) + "\n")
    return path


def _no_work(monkeypatch: pytest.MonkeyPatch, exc: BaseException | None = None) -> None:
    """Make every runner fail loudly (``exc`` None) or raise ``exc`` when work starts."""
    import importlib

    def runner(*args: object, **kwargs: object) -> None:
        if exc is None:
            raise AssertionError("the work started before the outputs were checked")
        raise exc

    for module, name in RUNNERS.values():
        if module == "sshc.sim.experiments":
            pytest.importorskip("mujoco")
        monkeypatch.setattr(importlib.import_module(module), name, runner)


def _one_line(err: str) -> str:
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1, err
    assert "Traceback" not in err
    return lines[0]


def _unwritable(tmp_path: Path) -> dict[str, Path]:
    a_file = tmp_path / "a_file"
    a_file.write_text("keep")
    return {"under_a_file": a_file / "sub", "proc": Path("/proc/sshc-test/x"), "a_file": a_file}


@pytest.mark.parametrize("command", list(RUNNERS))
@pytest.mark.parametrize("where", ["under_a_file", "proc", "a_file"])
def test_unwritable_out_folder_fails_before_any_work(
    command: str,
    where: str,
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
) -> None:
    _no_work(monkeypatch)
    out = _unwritable(tmp_path)[where]
    assert main(_folder_command(command, out)) == 2
    line = _one_line(capsys.readouterr().err)
    assert line.startswith("sshc ") and str(out) in line
    assert (tmp_path / "a_file").read_text() == "keep"


@pytest.mark.parametrize("where", ["under_a_file", "proc", "folder"])
@pytest.mark.parametrize("action", ["plot", "fit"])
def test_unwritable_out_file_fails_before_any_work(
    action: str,
    where: str,
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
) -> None:
    import sshc.cli.synergy as cli_synergy
    import sshc.synergy.files as files

    def refuse(*args: object, **kwargs: object) -> None:
        raise AssertionError("the input was read before the output was checked")

    monkeypatch.setattr(files, "load_synergy", refuse)
    monkeypatch.setattr(cli_synergy, "read_postures_csv", refuse)
    (tmp_path / "folder.xml").mkdir()
    targets = {
        "under_a_file": _unwritable(tmp_path)["under_a_file"] / "x.xml",
        "proc": Path("/proc/sshc-test/x.xml"),
        "folder": tmp_path / "folder.xml",
    }
    out = targets[where]
    if action == "plot":
        args = ["synergy", "plot", str(_eigen_file(tmp_path)), "--out", str(out)]
    else:
        args = ["synergy", "fit", str(_csv_file(tmp_path)), "--dims", "1", "--out", str(out)]
    assert main(args) == 2
    assert str(out) in _one_line(capsys.readouterr().err)


def _inputs(tmp_path: Path) -> dict[str, list[str]]:
    missing, folder, garbage = tmp_path / "missing.xml", tmp_path / "dir", tmp_path / "garbage.xml"
    folder.mkdir()
    garbage.write_bytes(b"\x00\xff not xml")
    out = ["--out", str(tmp_path / "out")]
    cases: dict[str, list[str]] = {}
    for label, path in (("missing", missing), ("folder", folder), ("garbage", garbage)):
        cases[f"show-{label}"] = ["synergy", "show", str(path), "--position", "0"]
        cases[f"plot-{label}"] = ["synergy", "plot", str(path), "--out", str(tmp_path / "p.png")]
        cases[f"fit-{label}"] = ["synergy", "fit", str(path), "--dims", "1", "--out", str(tmp_path / "f.xml")]
        cases[f"evaluate-{label}"] = ["evaluate", "--file", str(path), *out]
        cases[f"faults-mpl-{label}"] = ["faults", "--hand", "mpl", "--file", str(path), *out]
        cases[f"faults-human20-{label}"] = ["faults", "--hand", "human20", "--file", str(path), *out]
        cases[f"sim-{label}"] = ["sim", "--hand", "mpl", "--roc", str(path), *out]
    cases["evaluate-empty-data"] = ["evaluate", "--data", str(folder), *out]
    cases["faults-human20-empty-data"] = ["faults", "--hand", "human20", "--data", str(folder), *out]
    return cases


@pytest.mark.parametrize(
    "case",
    [
        f"{c}-{k}"
        for c in ("show", "plot", "fit", "evaluate", "faults-mpl", "faults-human20", "sim")
        for k in ("missing", "folder", "garbage")
    ]
    + ["evaluate-empty-data", "faults-human20-empty-data"],
)
def test_unreadable_input_is_one_line(
    case: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    _no_work(monkeypatch)
    assert main(_inputs(tmp_path)[case]) == 2
    line = _one_line(capsys.readouterr().err)
    assert line.startswith("sshc ")
    assert not (tmp_path / "out").exists() or not any((tmp_path / "out").iterdir())


def test_missing_data_says_what_it_is_and_how_to_point_at_it(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["evaluate", "--hand", "human20", "--data", str(tmp_path), "--out", str(tmp_path / "o")]) == 2
    line = _one_line(capsys.readouterr().err)
    assert "GraspIt!" in line and "SSHC_DATA" in line and "--data" in line
    assert main(["evaluate", "--data", str(tmp_path), "--out", str(tmp_path / "o")]) == 2
    line = _one_line(capsys.readouterr().err)
    assert "MiniVIE" in line and "--file builtin" in line


@pytest.mark.parametrize("command", list(RUNNERS))
@pytest.mark.parametrize(
    ("exc", "status", "message"),
    [(KeyboardInterrupt(), EXIT_INTERRUPTED, "interrupted"), (BrokenPipeError(), EXIT_BROKEN_PIPE, None)],
)
def test_interrupt_and_closed_pipe_in_every_command(
    command: str,
    exc: BaseException,
    status: int,
    message: str | None,
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
) -> None:
    _no_work(monkeypatch, exc)
    out = tmp_path / "out"
    assert main(_folder_command(command, out)) == status
    err = capsys.readouterr().err
    if message is None:
        assert "Traceback" not in err and "sshc" not in err
    else:
        assert message in _one_line(err)
    assert not any(out.iterdir()), "a run that did not finish left files"
    assert [p.name for p in tmp_path.iterdir()] == ["out"], "a staging folder was left behind"


def _env() -> dict[str, str]:
    return {**os.environ, "PYTHONPATH": str(SRC), "MPLBACKEND": "Agg"}


def _closed_pipe_run(args: list[str]) -> subprocess.CompletedProcess[bytes]:
    read, write = os.pipe()
    os.close(read)  # the reader is gone before the command writes anything
    try:
        return subprocess.run(
            [sys.executable, "-m", "sshc", *args],
            stdout=write,
            stderr=subprocess.PIPE,
            env=_env(),
            timeout=120,
        )
    finally:
        os.close(write)


@pytest.mark.parametrize("args", [["--help"], ["synergy", "show", "EG", "--position", "0.5,0.5"]])
def test_closed_pipe_ends_quietly(args: list[str], tmp_path: Path) -> None:
    args = [str(_eigen_file(tmp_path)) if a == "EG" else a for a in args]
    done = _closed_pipe_run(args)
    # argparse itself ignores a failed write of --help (status 0); a command's output ends with 141.
    assert done.returncode == (0 if args == ["--help"] else EXIT_BROKEN_PIPE)
    assert done.stderr == b""


def _wait_for_staging(parent: Path, proc: subprocess.Popen[bytes]) -> Path:
    for _ in range(1200):
        found = [p for p in parent.iterdir() if ".partial-" in p.name]
        if found:
            return found[0]
        assert proc.poll() is None, proc.stderr.read() if proc.stderr else b""
        time.sleep(0.05)
    raise AssertionError("the run never started")


def test_ctrl_c_is_one_line_and_leaves_nothing(tmp_path: Path) -> None:
    out = tmp_path / "run"
    proc = subprocess.Popen(
        [sys.executable, "-m", "sshc", "reproduce", "--trials", "1", "--out", str(out)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        env=_env(),
        # A shell that starts the suite in the background ignores SIGINT for it, and Python then
        # keeps it ignored: give the command the default disposition a terminal's Ctrl-C meets.
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )
    _wait_for_staging(tmp_path, proc)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == EXIT_INTERRUPTED
    assert _one_line(err.decode()) == "sshc reproduce: interrupted"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run"] and not any(out.iterdir())


def test_a_killed_run_leaves_the_last_set_whole_and_its_leftovers_are_cleaned(tmp_path: Path) -> None:
    out = tmp_path / "run"
    with OutputSet(out, "reproduce") as first:
        first.write_json("metrics.json", {"run": 1})
        (first.path("fig5.png")).write_bytes(b"figure of run 1")
        first.commit()
    proc = subprocess.Popen(
        [sys.executable, "-m", "sshc", "reproduce", "--trials", "1", "--out", str(out)],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        env=_env(),
    )
    staging = _wait_for_staging(tmp_path, proc)
    (staging / "fig5.png").write_bytes(b"half of run 2")  # as if run 2 had written its figure
    proc.kill()
    proc.wait(timeout=60)
    assert (out / "fig5.png").read_bytes() == b"figure of run 1"  # never one run's figure beside another's
    assert '"run": 1' in (out / "metrics.json").read_text()
    (out / ".metrics.json.999999999-abcd.tmp").write_text("a temporary of a killed writer")
    OutputSet(out, "reproduce").discard()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run"], "the killed run's staging folder remains"
    assert sorted(p.name for p in out.iterdir()) == ["fig5.png", "metrics.json", "reproduce.manifest.json"]


def test_version_and_python_m(capsys: pytest.CaptureFixture[str]) -> None:
    from sshc import __version__

    with pytest.raises(SystemExit) as exc:
        main(["--version"])
    assert exc.value.code == 0 and capsys.readouterr().out.strip() == f"sshc {__version__}"
    done = subprocess.run(
        [sys.executable, "-m", "sshc", "--help"], capture_output=True, env=_env(), timeout=120
    )
    assert done.returncode == 0 and b"reproduce" in done.stdout and b"docs/metrics.md" in done.stdout
