"""Lab Streaming Layer: a command inlet and an outlet of what the loop did (needs ``pylsl``).

The inlet resolves a stream by name or type once, at start-up (up to ``resolve_s``), and then
pulls whatever is queued each tick without waiting, keeping the newest sample. The outlet
publishes, per tick, the joint command (N), the control-space estimate (M), the tick's latency
(s) and the watchdog state (0/1), so LabRecorder can record the session beside the EMG.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from sshc._validate import FloatArray
from sshc.runtime.mapping import CommandMap
from sshc.runtime.protocols import PacketCounts

__all__ = ["LslOutlet", "LslSource", "import_pylsl"]


def import_pylsl() -> Any:
    """The ``pylsl`` module; a one-line ``ValueError`` if it (or its liblsl) is missing."""
    try:
        import pylsl
    except (ImportError, RuntimeError) as exc:
        raise ValueError(f"LSL needs pylsl (pip install 'sshc[runtime]'): {exc}") from None
    return pylsl


class LslSource:
    """Commands from an LSL stream of ``mapping.n_outputs`` channels.

    Parameters
    ----------
    mapping : CommandMap
    name, stream_type : str
        Resolve by name if given, else by type.
    resolve_s : float
        How long start-up waits for the stream.
    hold_s : float
        A sample is the command for this long after it was pulled; then NaN.
    """

    def __init__(
        self,
        mapping: CommandMap,
        *,
        name: str = "",
        stream_type: str = "",
        resolve_s: float = 5.0,
        hold_s: float = 0.05,
        max_samples: int = 1024,
    ) -> None:
        pylsl = import_pylsl()
        prop, value = ("name", name) if name else ("type", stream_type)
        if not value:
            raise ValueError("source.lsl: give stream_name or stream_type")
        found = pylsl.resolve_byprop(prop, value, 1, resolve_s)
        if not found:
            raise ValueError(f"source.lsl: no LSL stream with {prop} {value!r} found in {resolve_s} s")
        info = found[0]
        if info.channel_count() != mapping.n_outputs:
            raise ValueError(
                f"source.lsl: stream {value!r} has {info.channel_count()} channels, "
                f"source.n_outputs is {mapping.n_outputs}"
            )
        self.inlet = pylsl.StreamInlet(info, max_buflen=1, max_chunklen=max_samples)
        self.inlet.open_stream(timeout=resolve_s)
        self.mapping = mapping
        self.n_controls = mapping.n_controls
        self.max_samples = max_samples
        self.hold_s = float(hold_s)
        self.counts = PacketCounts()
        self._command = np.full(self.n_controls, math.nan)
        self._at = -math.inf

    def read(self, now: float) -> FloatArray:
        try:
            samples, _ = self.inlet.pull_chunk(timeout=0.0, max_samples=self.max_samples)
        except Exception:  # a lost stream: nothing this tick, the watchdog acts
            samples = []
            self.counts.drop("error")
        self.counts.received += len(samples)
        for i in range(len(samples) - 1, -1, -1):
            u = np.asarray(samples[i], dtype=np.float64)
            if u.shape != (self.mapping.n_outputs,) or not np.all(np.isfinite(u)):
                self.counts.drop("nonfinite" if u.shape == (self.mapping.n_outputs,) else "length")
                continue
            self.counts.accepted += 1
            self.counts.superseded += i
            self._command, self._at = self.mapping.apply(u), now
            break
        if now - self._at > self.hold_s:
            self.counts.stale_ticks += 1
            return np.full(self.n_controls, math.nan)
        return self._command.copy()

    def close(self) -> None:
        self.inlet.close_stream()


class LslOutlet:
    """Publishes ``[joint command (N), estimate (M), latency_s, watchdog]`` per tick as float32."""

    def __init__(
        self, name: str, n_joints: int, n_controls: int, rate_hz: float, source_id: str = "sshc"
    ) -> None:
        pylsl = import_pylsl()
        self.channels = n_joints + n_controls + 2
        info = pylsl.StreamInfo(name, "Control", self.channels, rate_hz, "float32", source_id)
        chans = info.desc().append_child("channels")
        labels = [f"q{i}" for i in range(n_joints)] + [f"p{i}" for i in range(n_controls)]
        for label in [*labels, "latency_s", "watchdog"]:
            chans.append_child("channel").append_child_value("label", label)
        self.outlet = pylsl.StreamOutlet(info)
        self._sample = np.zeros(self.channels, dtype=np.float32)

    def push(self, command: FloatArray, position: FloatArray, latency: float, watchdog: bool) -> None:
        n, m = command.shape[0], position.shape[0]
        s = self._sample
        s[:n], s[n : n + m], s[n + m], s[n + m + 1] = command, position, latency, float(watchdog)
        self.outlet.push_sample(s)

    def close(self) -> None:
        del self.outlet
