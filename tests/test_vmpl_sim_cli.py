"""``sshc vmpl-sim``'s scheduled silence and JSON summary: option parsing, the schedule, the exit line."""

from __future__ import annotations

import json
import math
import os
import signal
import threading
import time

import pytest

from runtime_helpers import Sink, config, wait_readable
from sshc.cli.vmpl_sim import main, parse_origin, parse_silences
from sshc.runtime.config import build_synergy, to_toml
from sshc.runtime.plants import make_plant
from sshc.runtime.vmpl import encode_command, mpl_limits_rad
from sshc.runtime.vmpl_sim import VmplSimulator, in_windows

CFG = config()


@pytest.fixture(scope="module")
def plant():
    g = build_synergy(CFG)
    return lambda: make_plant(g, physics=False, obj="none", noise_sd=0.0, seed=0, dt=0.02)


def test_silences_parse_in_order_as_windows() -> None:
    assert parse_silences([]) == ()
    assert parse_silences(["0.5:1", "3:0.25", "0:2e-1"]) == ((0.5, 1.5), (3.0, 3.25), (0.0, 0.2))


@pytest.mark.parametrize(
    ("text", "what"),
    [
        ("1", "START:DURATION"),
        ("a:1", "START 'a'"),
        ("1:b", "DURATION 'b'"),
        ("-1:1", "START must be >= 0"),
        ("1:0", "DURATION must be > 0"),
        ("1:-2", "DURATION must be > 0"),
        ("nan:1", "finite"),
        ("1:inf", "finite"),
    ],
)
def test_bad_silences_are_one_line_errors_naming_the_option(text: str, what: str) -> None:
    with pytest.raises(ValueError, match=f"^--silent: .*{what}") as info:
        parse_silences(["0:1", text])
    assert "\n" not in str(info.value) and repr(text) in str(info.value)


def test_origins_parse() -> None:
    assert parse_origin("step") == "step" and parse_origin("command") == "command"
    assert parse_origin("1734400000.25") == 1734400000.25


@pytest.mark.parametrize("text", ["later", "0", "-5", "nan", "inf", ""])
def test_bad_origins_are_refused(text: str) -> None:
    with pytest.raises(ValueError, match=r"^--silent-origin: ") as info:
        parse_origin(text)
    assert "\n" not in str(info.value)


@pytest.mark.parametrize(
    ("argv", "option"),
    [
        (["--silent", "2"], "--silent"),
        (["--silent-origin", "soon"], "--silent-origin"),
        (["--duration", "-1"], "--duration"),
        (["--duration", "nan"], "--duration"),
    ],
)
def test_the_command_refuses_bad_options_in_one_line(capsys, argv: list[str], option: str) -> None:
    assert main([*argv, "--listen", "127.0.0.1:0"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"sshc vmpl-sim: {option}: ")


def test_windows_are_half_open() -> None:
    w = ((0.5, 1.5), (3.0, 3.25))
    assert [in_windows(t, w) for t in (0.0, 0.5, 1.0, 1.5, 2.9, 3.0, 3.25)] == [
        False,
        True,
        True,
        False,
        False,
        True,
        False,
    ]
    assert not in_windows(1.0, ())


def test_the_schedule_counts_from_its_origin(plant) -> None:
    silences = ((0.1, 0.2),)
    # a Unix time: 0.15 s ago puts now inside the window, now puts it before
    inside = VmplSimulator(*plant(), listen=("127.0.0.1", 0), silences=silences, origin=time.time() - 0.15)
    before = VmplSimulator(*plant(), listen=("127.0.0.1", 0), silences=silences, origin=time.time())
    # the first datagram on the command port: no origin (nothing withheld) until one comes
    by_command = VmplSimulator(*plant(), listen=("127.0.0.1", 0), silences=((0.0, 10.0),), origin="command")
    try:
        now = time.perf_counter()
        assert inside.quiet(now) and not before.quiet(now)
        assert by_command.origin is None and not by_command.quiet(now)
        lower, upper = mpl_limits_rad()
        by_command.endpoint.send(encode_command((lower + upper) / 2), by_command.address)
        assert wait_readable(by_command.endpoint.fileno())
        by_command.poll()
        assert by_command.origin is not None and by_command.quiet(time.perf_counter())
    finally:
        for sim in (inside, before, by_command):
            sim.close()


def test_bad_schedules_are_refused(plant) -> None:
    with pytest.raises(ValueError, match=r"^origin: "):
        VmplSimulator(*plant(), listen=("127.0.0.1", 0), origin="later")
    with pytest.raises(ValueError, match=r"^origin: "):
        VmplSimulator(*plant(), listen=("127.0.0.1", 0), origin=math.nan)
    with pytest.raises(ValueError, match=r"^silences: "):
        VmplSimulator(*plant(), listen=("127.0.0.1", 0), silences=((1.0, 0.5),))


def _json_line(out: str) -> dict:
    lines = out.strip().splitlines()
    assert len(lines) == 1
    return json.loads(lines[0])


def test_the_summary_counts_what_was_sent_and_withheld(capsys, tmp_path) -> None:
    cfg = tmp_path / "run.toml"
    cfg.write_text(to_toml(CFG))
    sink = Sink()
    try:
        argv = ["--quiet", "--summary-json", "--duration", "0.4", "--object", "none", "--config", str(cfg)]
        argv += ["--listen", "127.0.0.1:0", "--send-to", f"127.0.0.1:{sink.address[1]}"]
        assert main([*argv, "--silent", "0.05:0.2"]) == 0
        summary = _json_line(capsys.readouterr().out)
        got = len(sink.collect())
    finally:
        sink.close()
    keys = {"steps", "commands", "out_of_limits", "percepts_sent", "silent_steps", "send_errors"}
    assert set(summary) == keys
    assert summary["steps"] > 0 and summary["silent_steps"] > 0
    assert summary["percepts_sent"] + summary["silent_steps"] == summary["steps"]
    assert summary["percepts_sent"] == got
    assert summary["commands"]["received"] == 0 and summary["out_of_limits"] == 0


def test_sigterm_ends_it_with_the_summary(capsys, tmp_path) -> None:
    cfg = tmp_path / "run.toml"
    cfg.write_text(to_toml(CFG))
    sink = Sink()

    def terminate_once_running() -> None:
        if wait_readable(sink.sock.fileno(), 10.0):  # it sends percepts: its handlers are in place
            os.kill(os.getpid(), signal.SIGTERM)

    killer = threading.Thread(target=terminate_once_running, daemon=True)
    killer.start()
    try:
        argv = ["--quiet", "--summary-json", "--duration", "20", "--object", "none", "--config", str(cfg)]
        argv += ["--listen", "127.0.0.1:0", "--send-to", f"127.0.0.1:{sink.address[1]}"]
        t0 = time.monotonic()
        assert main(argv) == 0
        elapsed = time.monotonic() - t0
    finally:
        killer.join(1.0)
        sink.close()
    assert elapsed < 10.0  # stopped by the signal, not by --duration
    summary = _json_line(capsys.readouterr().out)
    assert summary["steps"] >= 1 and summary["percepts_sent"] == summary["steps"]
    assert summary["send_errors"] == 0
