"""Lab Streaming Layer on this machine: an outlet to the runtime's inlet, the runtime's outlet to an inlet."""

from __future__ import annotations

import time
import uuid

import numpy as np
import pytest

pylsl = pytest.importorskip("pylsl", reason="pylsl is not installed (pip install 'sshc[runtime]')")

from runtime_helpers import wait_for  # noqa: E402
from sshc.runtime.lsl import LslOutlet, LslSource  # noqa: E402
from sshc.runtime.mapping import CommandMap  # noqa: E402


def test_lsl_round_trip_commands_in_and_the_loop_out() -> None:
    name = f"sshc-test-{uuid.uuid4().hex[:8]}"
    info = pylsl.StreamInfo(name, "EMGControl", 2, 100.0, "float32", name)
    decoder = pylsl.StreamOutlet(info)
    source = LslSource(CommandMap(2, (1,), (2.0,), (-1.0,), (0.0,)), name=name, resolve_s=5.0, hold_s=10.0)
    try:
        wait_for(lambda: decoder.have_consumers(), timeout=5.0)
        got = np.full(1, np.nan)

        def pushed() -> bool:
            decoder.push_sample([0.1, 0.25])
            got[:] = source.read(time.perf_counter())
            return bool(np.isfinite(got[0]))

        assert wait_for(pushed, timeout=5.0)
        assert got[0] == pytest.approx(-0.5)
        assert source.counts.accepted >= 1
        assert (
            source.counts.received
            == source.counts.accepted + source.counts.superseded + source.counts.n_dropped
        )
    finally:
        source.close()

    out_name = f"sshc-out-{uuid.uuid4().hex[:8]}"
    outlet = LslOutlet(out_name, 20, 1, 50.0)
    found = pylsl.resolve_byprop("name", out_name, 1, 5.0)
    assert found and found[0].channel_count() == 23
    inlet = pylsl.StreamInlet(found[0])
    inlet.open_stream(timeout=5.0)
    samples: list[list[float]] = []

    def received() -> bool:
        outlet.push(np.linspace(0, 1, 20), np.array([0.4]), 0.001, True)
        chunk, _ = inlet.pull_chunk(timeout=0.0)
        samples.extend(chunk)
        return bool(samples)

    assert wait_for(received, timeout=5.0)
    np.testing.assert_allclose(samples[-1][:20], np.linspace(0, 1, 20), rtol=1e-6)
    assert samples[-1][20:] == pytest.approx([0.4, 0.001, 1.0])
    inlet.close_stream()
    outlet.close()


def test_a_missing_stream_is_a_one_line_error() -> None:
    with pytest.raises(ValueError, match="no LSL stream"):
        LslSource(CommandMap.identity(1), name=f"absent-{uuid.uuid4().hex}", resolve_s=0.3)
