"""The loop in process: a session, its recording and replay, shutdown, signals, the CLI's errors."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from runtime_helpers import ROC, Sink, config
from sshc.cli.main import main
from sshc.runtime.config import build_controller, build_synergy
from sshc.runtime.links import VmplLink
from sshc.runtime.loop import Runtime
from sshc.runtime.recording import read_recording
from sshc.runtime.replay import replay
from sshc.runtime.session import build_session
from sshc.runtime.sources import ScriptedSource

SRC = Path(__file__).resolve().parents[1] / "src"


def test_in_process_session_records_and_replays_bit_for_bit(tmp_path) -> None:
    path = tmp_path / "s.csv"
    c = config(link__kind="kinematic", loop__rate_hz=1000.0, controller__dt_s=0.02, recording__path=str(path))
    rt = build_session(c)
    rt.run(max_ticks=120)
    rt.shutdown()
    rec = read_recording(path)
    assert rec.data.shape[0] == 120 and rec.end is not None
    assert rec.end["controller"]["steps"] == 120
    assert rec.metadata["config"]["synergy"]["file"] == os.path.abspath(ROC)
    # numpy reads the same numbers
    loaded = np.loadtxt(path, delimiter=",", skiprows=2)
    np.testing.assert_array_equal(loaded, rec.data)
    result = replay(rec)
    assert result.identical and result.first_mismatch == -1
    # a changed recording is caught
    tampered = rec._replace(data=rec.data.copy())
    tampered.data[50, rec.columns.index("fb_3")] += 1e-3
    changed = replay(tampered)
    assert not changed.identical and changed.first_mismatch == 50


def test_recording_is_readable_by_pandas(tmp_path) -> None:
    pd = pytest.importorskip("pandas")
    path = tmp_path / "s.csv"
    rt = build_session(config(link__kind="kinematic", loop__rate_hz=1000.0, recording__path=str(path)))
    rt.run(max_ticks=20)
    rt.shutdown()
    frame = pd.read_csv(path, comment="#")
    assert frame.shape == (20, len(read_recording(path).columns))


def test_a_recording_cut_short_still_reads(tmp_path) -> None:
    path = tmp_path / "s.csv"
    rt = build_session(config(link__kind="kinematic", loop__rate_hz=1000.0, recording__path=str(path)))
    rt.run(max_ticks=30)
    rt.recorder._fh.flush()  # what a crash leaves: no end line, maybe half a row
    text = path.read_text()
    path.write_text(text[: len(text) - 7])
    rec = read_recording(path)
    assert rec.end is None and rec.data.shape[0] == 29
    rt.shutdown()


def test_shutdown_sends_the_last_safe_posture() -> None:
    sink = Sink()
    c = config()
    g = build_synergy(c)
    link = VmplLink(sink.address, ("127.0.0.1", 0))
    rt = Runtime(build_controller(c, g), ScriptedSource(np.full((50, 1), 0.5)), link, rate_hz=50.0)
    for _ in range(40):
        rt.tick()
    rt.shutdown()
    sent = sink.commands()
    assert sent.shape[0] == 43
    np.testing.assert_array_equal(sent[-3:], np.tile(sent[-4], (3, 1)))
    np.testing.assert_array_equal(sent[-1, 7:], rt.last_safe.astype(np.float32))
    sink.close()


def test_a_failing_device_or_controller_never_escapes_the_loop() -> None:
    c = config(link__kind="kinematic")
    rt = build_session(c)

    class Broken:
        n_controls = 1
        counts = rt.source.counts

        def read(self, now: float) -> np.ndarray:
            raise RuntimeError("decoder crashed")

        def close(self) -> None:
            pass

    rt.source = Broken()
    real_step = rt.controller.step
    rt.controller.step = lambda fb, cmd: np.full(20, np.nan)
    rec = rt.tick()
    assert np.all(np.isfinite(rec.output)) and rt.errors == {"source": 1, "controller": 1}
    rt.controller.step = real_step
    for _ in range(10):
        assert np.all(np.isfinite(rt.tick().output))
    rt.shutdown()


def test_sigterm_stops_gracefully_and_closes_the_recording(tmp_path) -> None:
    path = tmp_path / "s.csv"
    env = {**os.environ, "PYTHONPATH": str(SRC)}
    proc = subprocess.Popen(
        [
            sys.executable,
            "-c",
            "from sshc.cli.main import main; raise SystemExit(main())",
            "run",
            "--quiet",
            "--link",
            "kinematic",
            "--duration",
            "30",
            "--record",
            str(path),
            "--set",
            f"synergy.file='{ROC}'",
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
    )
    deadline = time.monotonic() + 20
    while time.monotonic() < deadline and (not path.exists() or path.stat().st_size < 5000):
        time.sleep(0.1)
    proc.send_signal(signal.SIGTERM)
    out, err = proc.communicate(timeout=20)
    assert proc.returncode == 0, err
    assert "stopped: SIGTERM" in out
    rec = read_recording(path)
    assert rec.end is not None and rec.data.shape[0] > 0


def test_cli_writes_config_and_refuses_bad_input(tmp_path, capsys) -> None:
    cfg = tmp_path / "c.toml"
    assert main(["run", "--write-config", str(cfg), "--rate", "500"]) == 0
    assert "rate_hz = 500.0" in cfg.read_text()
    assert main(["run", "--write-config", str(cfg)]) == 2
    assert "exists" in capsys.readouterr().err
    bad = tmp_path / "bad.toml"
    bad.write_text("[loop]\nrate_hz = 'fast'\n")
    assert main(["run", "--config", str(bad)]) == 2
    err = capsys.readouterr().err.strip()
    assert "loop.rate_hz" in err and "\n" not in err
    assert main(["run", "--config", str(cfg), "--set", "source.kind='radio'"]) == 2
    assert "source.kind" in capsys.readouterr().err
    assert main(["replay", str(bad)]) == 2
    assert "not an sshc recording" in capsys.readouterr().err
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as busy:
        busy.bind(("127.0.0.1", 0))
        port = busy.getsockname()[1]
        args = ["--set", f"link.percepts_on='127.0.0.1:{port}'", "--set", f"synergy.file='{ROC}'"]
        assert main(["run", "--quiet", *args]) == 2
        err = capsys.readouterr().err.strip()
        assert err.startswith("sshc run: link.percepts_on: cannot listen") and "\n" not in err


def test_cli_replay_reports_and_plots(tmp_path, capsys) -> None:
    path = tmp_path / "s.csv"
    rt = build_session(config(link__kind="kinematic", loop__rate_hz=1000.0, recording__path=str(path)))
    rt.run(max_ticks=40)
    rt.shutdown()
    assert main(["replay", str(path)]) == 0
    out = capsys.readouterr().out
    assert "identical bit for bit" in out
    assert path.with_suffix(".png").stat().st_size > 1000


def test_the_recording_carries_the_controllers_nis_and_replay_reproduces_it(tmp_path) -> None:
    from sshc.diagnostics.consistency import nis_consistency
    from sshc.diagnostics.live import NIS_COLUMNS
    from sshc.runtime.loop import format_summary, status_line

    path = tmp_path / "s.csv"
    c = config(link__kind="kinematic", loop__rate_hz=1000.0, controller__dt_s=0.02, recording__path=str(path))
    rt = build_session(c)
    rt.run(max_ticks=120)
    line = status_line(rt)
    summary = rt.summary()
    rt.shutdown(summary)
    rec = read_recording(path)
    nis = np.stack([rec.column(name) for name in NIS_COLUMNS], axis=1)
    n_joints = rec.block("fb").shape[1]
    assert np.all(nis[:, 1] <= n_joints) and np.all(nis[:, 0] >= 0.0) and np.isfinite(nis[:, :4]).all()
    # the window flags are the offline check of the recorded per-tick NIS, tick by tick
    window = summary["nis"]["window"]
    offline = nis_consistency(nis[:, 0], nis[:, 1], window, summary["nis"]["alpha"])
    full = np.isfinite(offline.window_nis) & (offline.window_dof > 0)
    expected = np.where(offline.above, 1.0, np.where(offline.below, -1.0, 0.0))
    np.testing.assert_array_equal(nis[full, 4], expected[full])
    assert np.isnan(nis[~full, 4]).all()
    fb = summary["nis"]["feedback"]
    assert fb["windows"] == int(full.sum()) and fb["above"] == int(offline.above[full].sum())
    assert " | nis f " in line and "NIS (25-tick windows" in format_summary(summary)
    result = replay(rec)
    assert result.nis_compared and result.identical
    assert result.nis is not None and np.array_equal(result.nis, nis, equal_nan=True)
    tampered = rec._replace(data=rec.data.copy())
    tampered.data[60, rec.columns.index("nis_fb")] += 1e-9
    assert replay(tampered).first_mismatch == 60


def test_the_nis_tracker_can_be_switched_off_and_replay_follows(tmp_path) -> None:
    from sshc.diagnostics.live import NIS_COLUMNS

    path = tmp_path / "s.csv"
    c = config(link__kind="kinematic", loop__rate_hz=1000.0, loop__nis=False, recording__path=str(path))
    rt = build_session(c)
    rt.run(max_ticks=30)
    rt.shutdown()
    rec = read_recording(path)
    assert all(np.isnan(rec.column(name)).all() for name in NIS_COLUMNS)
    assert rec.end is not None and "nis" not in rec.end
    result = replay(rec)
    assert result.identical and result.nis_compared


def test_the_loop_settles_the_controllers_deferred_work_in_idle_time_and_replay_follows(tmp_path) -> None:
    path = tmp_path / "s.csv"
    c = config(link__kind="kinematic", loop__rate_hz=500.0, controller__dt_s=0.02, recording__path=str(path))
    rt = build_session(c)
    rt.run(max_ticks=300)
    rt.shutdown()
    settles = rt.summary()["idle_settles"]
    assert settles["settles"] > 0 and settles["estimate_s"] > 0.0
    rec = read_recording(path)
    assert rec.end is not None and rec.end["idle_settles"]["settles"] == settles["settles"]
    result = replay(rec)  # replay steps without a loop, settling only when a step must
    assert result.identical and result.first_mismatch == -1
