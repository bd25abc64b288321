"""Fuzzed packets on every decoder and through the loop: nothing escapes, nothing bad is sent."""

from __future__ import annotations

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from runtime_helpers import Sink, config, sender, wait_for
from sshc.runtime.config import build_controller, build_synergy
from sshc.runtime.libemg import LibEmgSource, parse_libemg
from sshc.runtime.links import VmplLink
from sshc.runtime.loop import Runtime
from sshc.runtime.mapping import CommandMap
from sshc.runtime.udp import DecodeError
from sshc.runtime.vmpl import PERCEPT_BYTES, decode_command, decode_percepts, encode_percepts

FLOATS = st.floats(allow_nan=True, allow_infinity=True, width=32)
texts = st.one_of(
    st.text(max_size=80).map(str.encode),
    st.lists(st.one_of(FLOATS, st.floats(min_value=-1e300, max_value=1e300)), max_size=6).map(
        lambda v: ("[" + " ".join(repr(x) for x in v) + "] 1.5\n").encode()
    ),
    st.binary(max_size=120),
)
percept_bytes = st.one_of(
    st.binary(max_size=800),
    st.sampled_from(PERCEPT_BYTES).flatmap(lambda n: st.binary(min_size=n, max_size=n)),
    st.lists(FLOATS, min_size=81, max_size=81).map(lambda v: np.array(v, "<f4").tobytes()),
)


@settings(max_examples=300, deadline=None)
@given(data=percept_bytes)
def test_percept_decoder_returns_or_raises_decode_error(data: bytes) -> None:
    try:
        p = decode_percepts(data)
    except DecodeError as exc:
        assert exc.reason == "size"
        return
    assert len(data) in PERCEPT_BYTES
    assert p.angles.shape == (27,) and not np.any(np.isinf(p.angles))


@settings(max_examples=300, deadline=None)
@given(data=st.one_of(st.binary(max_size=200), st.binary(min_size=108, max_size=108)))
def test_command_decoder_returns_finite_or_raises_decode_error(data: bytes) -> None:
    try:
        q = decode_command(data)
    except DecodeError as exc:
        assert exc.reason in ("size", "nonfinite")
        return
    assert np.all(np.isfinite(q))


@settings(max_examples=400, deadline=None)
@given(data=texts, n=st.integers(1, 6))
def test_libemg_parser_returns_finite_or_raises_decode_error(data: bytes, n: int) -> None:
    try:
        values, stamp = parse_libemg(data, n)
    except DecodeError as exc:
        assert exc.reason in ("size", "utf8", "format", "length", "nonfinite")
        return
    assert values.shape == (n,) and np.all(np.isfinite(values)) and np.isfinite(stamp)


_CFG = config(synergy__map="roc:Cylindrical Grasp")
_G = build_synergy(_CFG)


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    commands=st.lists(texts, min_size=1, max_size=6),
    percepts=st.lists(
        st.one_of(percept_bytes, st.just(encode_percepts(np.full(27, 0.2)))), min_size=1, max_size=6
    ),
)
def test_fuzzed_wire_never_breaks_the_loop(commands: list[bytes], percepts: list[bytes]) -> None:
    sink = Sink()
    source = LibEmgSource(CommandMap.identity(1), ("127.0.0.1", 0))
    link = VmplLink(sink.address, ("127.0.0.1", 0))
    tx = sender()
    try:
        rt = Runtime(build_controller(_CFG, _G), source, link, rate_hz=50.0)
        for k in range(max(len(commands), len(percepts))):
            for data, dest in ((commands, source.address), (percepts, link.address)):
                if k < len(data) and 0 < len(data[k]) <= 4096:
                    tx.sendto(data[k], dest)
            for _ in range(3):
                rt.tick()
        expected_cmd = sum(1 for d in commands if 0 < len(d) <= 4096)
        expected_fb = sum(1 for d in percepts if 0 < len(d) <= 4096)
        wait_for(
            lambda: (
                rt.tick() is not None
                and source.counts.received >= expected_cmd
                and link.counts.received >= expected_fb
            ),
            timeout=1.0,
        )
        for dev, n in ((source, expected_cmd), (link, expected_fb)):
            c = dev.counts
            assert c.received == n
            assert c.received == c.accepted + c.superseded + c.n_dropped
        assert not rt.errors
        out = sink.commands()
        assert out.shape[0] == link.sent
        assert np.all(np.isfinite(out))
        assert np.all(out >= link.lower.astype(np.float32) - 1e-6) and np.all(
            out <= link.upper.astype(np.float32) + 1e-6
        )
    finally:
        tx.close()
        source.close()
        link.close()
        sink.close()
