"""From a decoder's outputs to control-space velocities: selection, dead-band, sign and gain."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sshc._validate import FloatArray

__all__ = ["CommandMap"]


@dataclass(frozen=True)
class CommandMap:
    """``v[m] = sign[m] gain[m] s(u[outputs[m]])`` with ``s(x) = sign(x) max(|x| - deadband[m], 0)``.

    Parameters
    ----------
    n_outputs : int
        How many values the decoder sends (K).
    outputs : tuple of int, length M
        Which decoder output drives each control dimension.
    gain, sign, deadband : tuple of float, length M
        ``sign`` entries are +1 or -1; ``deadband`` >= 0 in the decoder's units.
    """

    n_outputs: int
    outputs: tuple[int, ...]
    gain: tuple[float, ...]
    sign: tuple[float, ...]
    deadband: tuple[float, ...]

    def __post_init__(self) -> None:
        m = len(self.outputs)
        if self.n_outputs < 1:
            raise ValueError(f"n_outputs: must be >= 1, got {self.n_outputs}")
        if m < 1:
            raise ValueError("outputs: needs at least one entry")
        for name in ("gain", "sign", "deadband"):
            if len(getattr(self, name)) != m:
                raise ValueError(
                    f"{name}: expected {m} entries (one per output), got {len(getattr(self, name))}"
                )
        if any(not 0 <= i < self.n_outputs for i in self.outputs):
            raise ValueError(
                f"outputs: every index must be in 0..{self.n_outputs - 1}, got {list(self.outputs)}"
            )
        if any(s not in (-1.0, 1.0) for s in self.sign):
            raise ValueError(f"sign: every entry must be +1 or -1, got {list(self.sign)}")
        if any(not (np.isfinite(g) and g > 0) for g in self.gain):
            raise ValueError(f"gain: every entry must be finite and > 0, got {list(self.gain)}")
        if any(not (np.isfinite(d) and d >= 0) for d in self.deadband):
            raise ValueError(f"deadband: every entry must be finite and >= 0, got {list(self.deadband)}")

    @classmethod
    def identity(cls, m: int) -> CommandMap:
        """Output m drives dimension m, unit gain, no dead-band."""
        return cls(m, tuple(range(m)), (1.0,) * m, (1.0,) * m, (0.0,) * m)

    @property
    def n_controls(self) -> int:
        return len(self.outputs)

    def apply(self, u: FloatArray) -> FloatArray:
        """Control-space velocity ``(M,)`` from decoder outputs ``(K,)``."""
        x = np.asarray(u, dtype=np.float64)[list(self.outputs)]
        shrunk = np.sign(x) * np.maximum(np.abs(x) - np.asarray(self.deadband), 0.0)
        return np.asarray(self.sign) * np.asarray(self.gain) * shrunk
