"""The runtime's pure parts: the vMPL wire format, LibEMG text, the command map, timing, config."""

from __future__ import annotations

import math
import tomllib

import numpy as np
import pytest

from runtime_helpers import DATA, ROC, config
from sshc.runtime.config import (
    build_controller,
    build_synergy,
    config_from_dict,
    default_config,
    load_config,
    to_toml,
)
from sshc.runtime.libemg import parse_libemg
from sshc.runtime.mapping import CommandMap
from sshc.runtime.sources import grasp_open_profile, key_velocity, read_profile_csv
from sshc.runtime.timing import TickStats, next_deadline
from sshc.runtime.udp import DecodeError
from sshc.runtime.vmpl import (
    COMMAND_BYTES,
    JOINT_NAMES,
    PERCEPT_BYTES,
    decode_command,
    decode_percepts,
    encode_command,
    encode_percepts,
    mpl_limits_rad,
)
from sshc.synergy.mpl import read_joint_limits_csv


def test_joint_order_and_limits_match_the_mpl_table() -> None:
    table = read_joint_limits_csv(DATA / "mpl_joints.csv")
    assert table.names == JOINT_NAMES
    lower, upper = mpl_limits_rad()
    np.testing.assert_allclose(lower, table.lower_rad)
    np.testing.assert_allclose(upper, table.upper_rad)


def test_command_is_27_little_endian_float32() -> None:
    q = np.linspace(-1.0, 1.0, 27)
    data = encode_command(q)
    assert len(data) == COMMAND_BYTES == 108
    np.testing.assert_array_equal(np.frombuffer(data, "<f4"), q.astype(np.float32))
    np.testing.assert_array_equal(decode_command(data), q.astype(np.float32).astype(np.float64))
    with pytest.raises(ValueError, match="finite"):
        encode_command(np.full(27, np.nan))
    with pytest.raises(DecodeError) as err:
        decode_command(data[:-4])
    assert err.value.reason == "size"


@pytest.mark.parametrize("extra", [None, "contacts", "tips15", "tips70"])
def test_percepts_interleave_angle_velocity_torque_per_joint(extra: str | None) -> None:
    a, v, t = np.arange(27) * 0.01, np.arange(27) * -0.1, np.arange(27) * 2.0
    contacts = np.arange(37) if extra else None
    tips = {"tips15": np.ones(15), "tips70": np.ones(70)}.get(extra or "")
    data = encode_percepts(a, v, t, contacts, tips)
    assert len(data) in PERCEPT_BYTES
    raw = np.frombuffer(data, "<f4", count=81).reshape(27, 3)
    np.testing.assert_array_equal(raw[:, 0], a.astype(np.float32))
    np.testing.assert_array_equal(raw[:, 2], t.astype(np.float32))
    p = decode_percepts(data)
    np.testing.assert_array_equal(p.angles, a.astype(np.float32))
    np.testing.assert_array_equal(p.velocity, v.astype(np.float32))
    assert (p.contacts is None) == (extra is None)
    if tips is not None:
        assert p.fingertips is not None and p.fingertips.shape == tips.shape


def test_percepts_of_other_sizes_are_dropped_and_nonfinite_angles_missing() -> None:
    for n in (0, 108, 323, 325, 400):
        with pytest.raises(DecodeError) as err:
            decode_percepts(bytes(n))
        assert err.value.reason == "size"
    raw = bytearray(encode_percepts(np.zeros(27)))
    raw[4 * 3 * 10 : 4 * 3 * 10 + 4] = np.array([np.nan], "<f4").tobytes()
    assert math.isnan(decode_percepts(bytes(raw)).angles[10])


def _libemg(values: np.ndarray, stamp: float = 1734400000.123) -> bytes:
    """A datagram as LibEMG builds it: numpy's str() of the array, a space, the time, a newline."""
    return (str(values) + " " + str(stamp) + "\n").encode("utf-8")


@pytest.mark.parametrize(
    "values",
    [
        np.array([0.12, -0.5]),
        np.array([1.0]),
        np.array([1e-7, -3.5e12, 0.0]),
        np.random.default_rng(1).normal(size=40),  # wrapped over several lines
        np.array([[0.25, -0.75]]),
    ],
)
def test_libemg_text_parses_exactly_as_numpy_printed_it(values: np.ndarray) -> None:
    data = _libemg(values)
    parsed, stamp = parse_libemg(data, values.size)
    printed = np.array(str(values).replace("[", " ").replace("]", " ").split(), dtype=np.float64)
    np.testing.assert_array_equal(parsed, printed)
    np.testing.assert_allclose(parsed, values.ravel(), rtol=1e-7, atol=1e-8)
    assert stamp == 1734400000.123


def test_libemg_wrapped_and_exponent_forms() -> None:
    with np.printoptions(linewidth=20):
        values = np.array([1.5e-9, 2.25, -3e8, 4.0, 5.0, 6.0])
        text = str(values)
    assert "\n" in text and "e" in text
    parsed, _ = parse_libemg((text + " 12.5\n").encode(), 6)
    np.testing.assert_array_equal(parsed, values)


@pytest.mark.parametrize(
    ("data", "reason"),
    [
        (b"", "size"),
        (b"\xff\xfe[ 1 ] 2", "utf8"),
        (b"1 2 3", "format"),
        (b"[ 1 2 ]", "format"),
        (b"[ 1 2 ] 3 4", "format"),
        (b"[ 1 x ] 3", "format"),
        (b"[ 1_0 2 ] 3", "format"),
        (b"[ 1 2 3 ] 3", "length"),
        (b"[ nan 2 ] 3", "nonfinite"),
        (b"[ 1 2 ] inf", "nonfinite"),
        (b"[[1 2]\n [3 4]] 5", "format"),
        (b"[ 1 2 ] 1" + b"0" * 3000, "size"),
    ],
)
def test_libemg_bad_text_is_dropped_with_a_reason(data: bytes, reason: str) -> None:
    with pytest.raises(DecodeError) as err:
        parse_libemg(data, 2)
    assert err.value.reason == reason


def test_command_map_selects_deadbands_signs_and_scales() -> None:
    cmap = CommandMap(3, (2, 0), (2.0, 0.5), (-1.0, 1.0), (0.1, 0.0))
    np.testing.assert_allclose(cmap.apply(np.array([0.4, 9.0, 0.3])), [-2.0 * 0.2, 0.5 * 0.4])
    np.testing.assert_array_equal(cmap.apply(np.array([0.0, 0.0, 0.05])), [0.0, 0.0])
    with pytest.raises(ValueError, match="outputs"):
        CommandMap(2, (2,), (1.0,), (1.0,), (0.0,))
    with pytest.raises(ValueError, match="sign"):
        CommandMap(2, (0,), (1.0,), (0.5,), (0.0,))


def test_deadlines_stay_on_the_grid() -> None:
    assert next_deadline(10.0, 0.02, 0, 10.001) == (1, 10.0 + 0.02)
    j, d = next_deadline(10.0, 0.02, 3, 10.171)  # late by several periods: skip to the next one ahead
    assert j == 9 and d == pytest.approx(10.18) and d > 10.171
    stats = TickStats(capacity=4)
    for i in range(10):
        stats.add(float(i), 0.001 * i, 0.0, overrun=i == 5, missed=2 if i == 5 else 0)
    s = stats.summary(1.0)
    assert (s.ticks, s.window, s.overruns, s.missed) == (10, 4, 1, 2)
    assert s.latency_max == pytest.approx(0.009) and s.rate_hz == pytest.approx(1.0)


def test_profiles_and_keys() -> None:
    v = grasp_open_profile(2, 0.02)
    assert v.shape == (375, 2) and np.all(v[:, 1] == 0)
    assert v[0, 0] == 0 and v[20, 0] == 0.5 and v[200, 0] == 0.05 and v[-1, 0] == -0.5
    assert key_velocity("q", 2, 0.3).tolist() == [0.3, 0.0]
    assert key_velocity("s", 2, 0.3).tolist() == [0.0, -0.3]
    assert key_velocity("z", 2, 0.3) is None


def test_profile_csv_is_sampled_with_a_hold(tmp_path) -> None:
    path = tmp_path / "p.csv"
    path.write_text("t,v0\n0,0\n0.05,1\n0.1,-1\n")
    np.testing.assert_array_equal(read_profile_csv(path, 1, 0.02)[:, 0], [0, 0, 0, 1, 1, -1])
    with pytest.raises(ValueError, match="columns"):
        read_profile_csv(path, 2, 0.02)


def test_config_round_trips_through_toml(tmp_path) -> None:
    c = config(loop__rate_hz=500.0, source__outputs=[1], link__arm="left")
    text = to_toml(c)
    assert config_from_dict(tomllib.loads(text)) == c
    path = tmp_path / "c.toml"
    path.write_text(text)
    assert load_config(path) == c
    assert c.command_address() == ("127.0.0.1", 25100) and c.percept_address() == ("127.0.0.1", 25101)
    assert default_config().command_address() == ("127.0.0.1", 25000)


@pytest.mark.parametrize(
    ("text", "key"),
    [
        ("[loop]\nrate_hz = -1\n", "loop.rate_hz"),
        ("[loop]\nrate = 5\n", "loop.rate"),
        ("[loops]\n", "loops"),
        ("[link]\nkind = 'serial'\n", "link.kind"),
        ("[link]\ncommand_to = 'localhost'\n", "link.command_to"),
        ("[source]\nlisten = '127.0.0.1:99999'\n", "source.listen"),
        ("[source]\ngain = ['a']\n", "source.gain"),
        ("[source]\noutputs = [0.5]\n", "source.outputs"),
        ("[recording]\nflush_s = true\n", "recording.flush_s"),
        ("[loop\n", "TOML"),
    ],
)
def test_config_errors_are_one_line_naming_the_key(tmp_path, text: str, key: str) -> None:
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(ValueError) as err:
        load_config(path)
    message = str(err.value)
    assert key in message and "\n" not in message and str(path) in message


def test_the_controller_is_built_from_the_config() -> None:
    c = config(synergy__map="roc:Cylindrical Grasp,Tip Grasp")
    g = build_synergy(c)
    ctl = build_controller(c, g)
    assert (g.n_controls, g.n_joints) == (2, 20)
    out = ctl.step(np.full(20, np.nan), np.array([np.nan, 0.1]))
    assert out.shape == (20,) and np.all(np.isfinite(out)) and ctl.summary()["steps"] == 1
    with pytest.raises(ValueError, match=r"synergy\.map"):
        build_synergy(config(synergy__map="roc:Nope"))
    with pytest.raises(ValueError, match=r"synergy\.file"):
        build_synergy(config(synergy__file=str(ROC) + ".missing"))
