"""The checks of a controller's construction arguments and step inputs, with one-line errors.

What :class:`~sshc.controllers.sshc.BatchedSSHC` and :class:`~sshc.controllers.sshc.SSHController`
refuse, and how they read what they accept; the common case (float64 arrays of the right shape)
passes with the fewest calls.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from sshc._validate import FloatArray
from sshc.features.base import Feature
from sshc.synergy.base import SynergyMap

__all__ = ["MAX_MAGNITUDE", "checked_features", "checked_inputs", "checked_row"]

#: Without fault handling, inputs beyond this magnitude are refused: their squares overflow.
MAX_MAGNITUDE = 1e150


def checked_features(features: Sequence[Feature]) -> tuple[Feature, ...]:
    """``features`` as a tuple, each with a name and ``start()``, no name twice (else ``ValueError``)."""
    out = tuple(features)
    names = []
    for i, feature in enumerate(out):
        if not callable(getattr(feature, "start", None)) or not isinstance(
            getattr(feature, "name", None), str
        ):
            raise ValueError(f"features[{i}]: {feature!r} is not a feature (needs a name and start())")
        names.append(feature.name)
    if len(set(names)) != len(names):
        raise ValueError(f"features: a feature is given twice ({names})")
    return out


def checked_inputs(
    feedback: ArrayLike | None,
    command: ArrayLike | None,
    size: int,
    synergy: SynergyMap,
    *,
    screened: bool,
) -> tuple[FloatArray, FloatArray]:
    """``feedback`` ``(B, N)`` and ``command`` ``(B, M)`` as float64 arrays, or a ``ValueError``.

    With ``screened`` (a controller with fault handling) None is every entry missing (NaN) and
    non-finite entries pass, for the screen to handle; without it they are refused, as are
    magnitudes beyond :data:`MAX_MAGNITUDE`.
    """
    b, g = size, synergy
    out: list[FloatArray] = []
    for name, value, dim in (("feedback", feedback, g.n_joints), ("command", command, g.n_controls)):
        if value is None:
            if not screened:
                raise ValueError(f"{name}: None (missing) is taken only by a controller with fault handling")
            out.append(np.full((b, dim), np.nan))
            continue
        fast = type(value) is np.ndarray and value.dtype == np.float64 and value.shape == (b, dim)
        # abs().max() is NaN or inf for any non-finite entry, so one comparison checks both.
        if fast and (screened or np.abs(value).max() <= MAX_MAGNITUDE):
            out.append(value)  # type: ignore[arg-type]
            continue
        arr = _real_array(name, value, f"real numbers of shape {(b, dim)}")
        if arr.shape != (b, dim):
            raise ValueError(f"{name}: expected shape {(b, dim)}, got {arr.shape}")
        if not screened and not (np.isfinite(arr).all() and np.all(np.abs(arr) <= MAX_MAGNITUDE)):
            bad = np.flatnonzero(~(np.abs(arr) <= MAX_MAGNITUDE).all(axis=0)).tolist()
            raise ValueError(
                f"{name}: non-finite entries or magnitudes beyond {MAX_MAGNITUDE:g} at indices {bad} "
                "(this controller has no fault handling)"
            )
        out.append(arr)
    return out[0], out[1]


def checked_row(name: str, value: ArrayLike | None, size: int) -> Any:
    """A 1-D ``value`` of length ``size`` as a ``(1, size)`` float64 row (None stays None)."""
    if value is None:
        return None
    if type(value) is np.ndarray and value.dtype == np.float64 and value.shape == (size,):
        return value[None, :]  # the common case, checked in full below otherwise
    arr = _real_array(name, value, f"a real numeric vector, got {type(value).__name__}")
    if arr.ndim != 1:
        raise ValueError(f"{name}: expected a 1-D vector, got an array of shape {arr.shape}")
    if arr.shape[0] != size:
        raise ValueError(f"{name}: expected length {size}, got length {arr.shape[0]}")
    return arr[None, :]


def _real_array(name: str, value: ArrayLike, expected: str) -> FloatArray:
    """``value`` as a float64 array, or a ``ValueError`` naming ``name`` (text and complex numbers
    are refused, not converted)."""
    if isinstance(value, (str, bytes)) or np.iscomplexobj(value):
        raise ValueError(f"{name}: expected real numbers, got {type(value).__name__}")
    try:
        return np.array(value, dtype=np.float64)
    except (TypeError, ValueError, OverflowError) as exc:
        raise ValueError(f"{name}: expected {expected}") from exc
