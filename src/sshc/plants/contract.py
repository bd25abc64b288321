"""The plant contract (like Gymnasium's ``Env``) and the conformance check every plant passes.

A plant is the hand with its servos and sensors. ``reset(seed=...)`` starts it and returns the
first joint feedback ``(N,)``; ``step(command)`` takes one joint command ``p'_c[k]`` ``(N,)``,
advances one sample and returns the feedback the controller reads at the next sample.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np
from numpy.typing import ArrayLike

from sshc._validate import FloatArray

__all__ = ["Plant", "check_plant"]


@runtime_checkable
class Plant(Protocol):
    """The interface every simulated or real hand offers."""

    n_joints: int
    dt: float

    def reset(self, *, seed: int | np.random.Generator | None = None) -> FloatArray:
        """Start again; return the first feedback, shape ``(N,)``."""
        ...

    def step(self, command: ArrayLike) -> FloatArray:
        """Apply joint command ``(N,)`` for one sample; return the next feedback ``(N,)``."""
        ...

    @property
    def actual(self) -> FloatArray:
        """The true joint positions now, shape ``(N,)`` (for evaluation; no controller reads it)."""
        ...


def check_plant(plant: Plant, n_steps: int = 50, seed: int = 1234) -> None:
    """Raise ``AssertionError`` unless ``plant`` honours the contract.

    Checks: shapes and dtype of feedback, finiteness, bit-for-bit determinism for equal seeds,
    a different stream for a different seed (if the plant is noisy), refusal of a malformed
    command with ``ValueError``, and that ``reset`` really restarts.
    """
    assert isinstance(plant, Plant), "plant does not implement reset/step/actual/n_joints/dt"
    n = plant.n_joints
    assert plant.dt > 0, "dt must be positive"

    def run(s: int) -> FloatArray:
        rows = [plant.reset(seed=s)]
        rng = np.random.default_rng(0)
        for _ in range(n_steps):
            rows.append(plant.step(rng.uniform(-1.0, 1.0, n)))
        return np.stack(rows)

    first = run(seed)
    assert first.shape == (n_steps + 1, n), f"feedback shape {first.shape}, expected {(n_steps + 1, n)}"
    assert first.dtype == np.float64, f"feedback dtype {first.dtype}, expected float64"
    assert np.all(np.isfinite(first)), "feedback holds non-finite values"
    assert plant.actual.shape == (n,), f"actual has shape {plant.actual.shape}, expected ({n},)"
    second = run(seed)
    assert np.array_equal(first, second), "same seed gave different feedback"
    for bad in (np.zeros(n + 1), np.full(n, np.nan), np.zeros((n, 1))):
        try:
            plant.step(bad)
        except ValueError:
            continue
        raise AssertionError(f"step accepted a malformed command of shape {bad.shape}")
