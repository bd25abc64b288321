"""Small metric helpers over time-major trajectories."""

from __future__ import annotations

import numpy as np

from sshc._validate import BoolArray, FloatArray

__all__ = ["first_time", "rms", "schedule", "window", "window_mean"]


def window(time: FloatArray, start: float, stop: float) -> BoolArray:
    """Boolean mask ``(T,)`` of samples with ``start <= t < stop``."""
    eps = 1e-9
    return (time >= start - eps) & (time < stop - eps)


def window_mean(values: FloatArray, time: FloatArray, start: float, stop: float) -> FloatArray:
    """Mean of ``values`` ``(T, ...)`` over the samples in ``[start, stop)``."""
    mask = window(time, start, stop)
    if not np.any(mask):
        raise ValueError(f"window [{start}, {stop}) s holds no samples")
    return np.asarray(values[mask].mean(axis=0))


def first_time(condition: BoolArray, time: FloatArray, after: float) -> float:
    """Seconds from ``after`` to the first sample at or after it where ``condition`` holds.

    NaN if it never holds: a missing event is reported as such, not as a large number.
    """
    idx = np.flatnonzero(condition & (time >= after - 1e-9))
    return float(time[idx[0]] - after) if idx.size else float("nan")


def rms(values: FloatArray) -> float:
    """Root mean square over all entries."""
    return float(np.sqrt(np.mean(np.square(values))))


def schedule(
    n_steps: int, n_controls: int, dt: float, segments: list[tuple[float, float, tuple[float, ...]]]
) -> FloatArray:
    """Piecewise-constant command velocities ``(T, M)``: ``(start_s, stop_s, velocity)`` segments."""
    out = np.zeros((n_steps, n_controls))
    time = np.arange(n_steps) * dt
    for start, stop, velocity in segments:
        out[window(time, start, stop)] = velocity
    return out
