"""How noisy is the resting hand's feedback, against the ``R_f`` the filter assumes?

The rest model's push test (:mod:`sshc.features.rest_cusum`) weighs the feedback with ``R_f``. If
the feedback is much quieter than that, a push reads as smaller than it is: on the paper's hand
with its ``R_f`` of 0.3, noise-free, a 1 s push of 0.3 of one finger carries 7.5 nats and is
never found; if it is much noisier, noise reads as pushes. So while the hand rests this module
measures the noise from the feedback itself, as the displacement test at rest does
(:mod:`sshc.features.push`): a white-noise reading's second difference has variance
``6 sigma^2``, and a resting hand's position does not move, so the mean of
``(y_k - 2 y_{k-1} + y_{k-2})^2 / (6 R_f[n, n])`` over the rest's readings and the joints is the
ratio of the noise's variance to the assumed one (1 when ``R_f`` is right).

The test uses the measured noise only where it differs from ``R_f`` by more than ``ratio`` in
standard deviation (:func:`noise_scale`), after at least ``samples`` second differences: within
that factor ``R_f`` is trusted, and the test's false alarms stay those it was set for (on the
paper's hand at its noise, 50 second differences of three joints put a measured sd under half the
true one more than four standard errors away). Where it is used, both the test's statistic and
the push it is tuned to are scaled by the measured sd (:func:`rescaled`), which leaves their
log-likelihood ratio that of a push of the same size in the measured noise; the push's per-sample
signal-to-noise ratio is still capped at the rest model's ``size``, so that quieter feedback finds
a push sooner without a test of a few samples.

Pure functions, batch-first (``B`` members, ``N`` joints); :class:`OneNoise` and
:func:`one_noise_step` are one member's, on Python floats, with the batch form's numbers (the
joints are summed in turn in both forms, so the sums are the same bits).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from sshc._validate import BoolArray, FloatArray

__all__ = [
    "OneNoise",
    "RestNoise",
    "as_one_noise",
    "as_rest_noise",
    "noise_scale",
    "noise_start",
    "noise_step",
    "one_noise_scale",
    "one_noise_step",
    "rescaled",
]

#: The smallest measured sd used, relative to ``R_f``'s (noise-free feedback measures 0).
SCALE_FLOOR = 1e-3


class RestNoise(NamedTuple):
    """The noise measured over the rest of B members.

    Attributes
    ----------
    recent : ndarray, shape (B, 2, N)
        The last two readings tested, the older first.
    readings : ndarray, shape (B,)
        How many readings of the rest were tested (``recent`` is full from 2).
    total : ndarray, shape (B,)
        Sum over the second differences and the joints of ``d^2 / (6 R_f[n, n])``.
    differences : ndarray, shape (B,)
        How many second differences ``total`` holds (each of N joints).
    weight : ndarray, shape (B, N)
        ``1 / (6 R_f[n, n] N)``, set when the rest begins.
    """

    recent: FloatArray
    readings: FloatArray
    total: FloatArray
    differences: FloatArray
    weight: FloatArray


def noise_start(size: int, n_joints: int, r_f: FloatArray | None = None) -> RestNoise:
    """B members with nothing measured; ``r_f`` (B, N, N): the noise the filter assumes (None:
    the weights are zero, as before any rest)."""
    weight: FloatArray = np.zeros((size, n_joints))
    if r_f is not None:
        weight = np.asarray(1.0 / (6.0 * n_joints * np.diagonal(r_f, axis1=1, axis2=2)), dtype=np.float64)
    return RestNoise(
        np.zeros((size, 2, n_joints)),
        np.zeros(size),
        np.zeros(size),
        np.zeros(size),
        weight,
    )


def noise_step(noise: RestNoise, feedback: FloatArray, testing: BoolArray) -> RestNoise:
    """The members ``testing`` (B,) take in their ``feedback`` (B, N); the others keep theirs."""
    full = testing & (noise.readings >= 2.0)
    second = feedback - 2.0 * noise.recent[:, 1] + noise.recent[:, 0]
    squares = second * second * noise.weight
    term = squares[:, 0]
    for n in range(1, squares.shape[1]):  # in turn, as one member's form sums them
        term = term + squares[:, n]
    total = np.where(full, noise.total + term, noise.total)
    differences = np.where(full, noise.differences + 1.0, noise.differences)
    shifted = np.stack([noise.recent[:, 1], feedback], axis=1)
    recent = np.where(testing[:, None, None], shifted, noise.recent)
    readings = np.where(testing, noise.readings + 1.0, noise.readings)
    return RestNoise(recent, readings, total, differences, noise.weight)


def noise_scale(noise: RestNoise, ratio: float, samples: int) -> tuple[FloatArray, BoolArray]:
    """The measured noise sd over the assumed (B,), at least :data:`SCALE_FLOOR`, and where the
    test uses it (B,): after ``samples`` second differences, outside ``[1 / ratio, ratio]``."""
    variance = noise.total / np.maximum(noise.differences, 1.0)
    scale = np.maximum(np.sqrt(variance), SCALE_FLOOR)
    used = (noise.differences >= samples) & ((scale * ratio < 1.0) | (scale > ratio))
    return scale, used


def rescaled(
    innovation: FloatArray,
    size: float | FloatArray,
    scale: FloatArray,
    used: BoolArray,
    n_directions: int,
    cap: float,
) -> tuple[FloatArray, FloatArray]:
    """The innovation (B, M) and the CUSUMs' sizes (a number, or (B, K)) of the members ``used``
    divided by their ``scale`` (B,), the sizes at most ``cap`` (a CUSUM tuned to more is a test of
    a few samples, whose false alarms follow the noise's tails); the others' as they were; the
    sizes as (B, K)."""
    sizes = np.broadcast_to(np.asarray(size, dtype=np.float64), (innovation.shape[0], n_directions))
    return (
        np.where(used[:, None], innovation / scale[:, None], innovation),
        np.where(used[:, None], np.minimum(sizes / scale[:, None], cap), sizes),
    )


class OneNoise(NamedTuple):
    """:class:`RestNoise` of one member on Python numbers: the last two readings tested (N floats
    each, the older first), the counts and the sum, and the weights."""

    older: list[float]
    newer: list[float]
    readings: float
    total: float
    differences: float
    weight: list[float]


def as_one_noise(noise: RestNoise) -> OneNoise:
    """Member 0 of ``noise`` as a :class:`OneNoise` (the same values)."""
    return OneNoise(
        noise.recent[0, 0].tolist(),
        noise.recent[0, 1].tolist(),
        float(noise.readings[0]),
        float(noise.total[0]),
        float(noise.differences[0]),
        noise.weight[0].tolist(),
    )


def as_rest_noise(one: OneNoise) -> RestNoise:
    """The :class:`RestNoise` of the member ``one`` holds (the same values)."""
    return RestNoise(
        np.array([[one.older, one.newer]], dtype=np.float64),
        np.array([one.readings]),
        np.array([one.total]),
        np.array([one.differences]),
        np.array([one.weight], dtype=np.float64),
    )


def one_noise_step(noise: OneNoise, feedback: list[float]) -> OneNoise:
    """:func:`noise_step` of one member that tests ``feedback`` (N floats)."""
    total, differences = noise.total, noise.differences
    if noise.readings >= 2.0:
        rows = zip(feedback, noise.newer, noise.older, noise.weight, strict=True)
        term = 0.0
        for n, (y, new, old, w) in enumerate(rows):
            second = y - 2.0 * new + old
            square = second * second * w
            term = square if n == 0 else term + square
        total, differences = total + term, differences + 1.0
    return OneNoise(noise.newer, feedback, noise.readings + 1.0, total, differences, noise.weight)


def one_noise_scale(noise: OneNoise, ratio: float, samples: int) -> tuple[float, bool]:
    """:func:`noise_scale` of one member."""
    scale = max(math.sqrt(noise.total / max(noise.differences, 1.0)), SCALE_FLOOR)
    return scale, noise.differences >= samples and (scale * ratio < 1.0 or scale > ratio)
