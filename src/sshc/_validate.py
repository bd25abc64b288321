"""Argument checks shared by the package: each names the argument and what is wrong with it."""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ["as_matrix", "as_nonnegative_int", "as_positive", "as_real", "as_spd_matrix", "as_vector"]

#: Arrays of floating-point numbers; the package creates float64 throughout.
FloatArray = NDArray[np.floating[Any]]
BoolArray = NDArray[np.bool_]


def _real_array(name: str, value: ArrayLike, what: str) -> FloatArray:
    """``value`` as a new float64 array; complex, boolean-free text and objects are refused."""
    if isinstance(value, (str, bytes)) or np.iscomplexobj(value):
        raise ValueError(f"{name}: expected a real numeric {what}, got {type(value).__name__}")
    try:
        return np.array(value, dtype=np.float64)
    except (TypeError, ValueError, OverflowError) as exc:
        raise ValueError(f"{name}: expected a real numeric {what}, got {type(value).__name__}") from exc


def as_real(name: str, value: object) -> float:
    """Return ``value`` as a Python float; text, booleans, complex numbers and NaN are refused."""
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ValueError(f"{name}: expected a real number, got {value!r}")
    out = float(value)
    if np.isnan(out):
        raise ValueError(f"{name}: expected a real number, got nan")
    return out


def as_vector(name: str, value: ArrayLike, size: int | None = None, *, finite: bool = True) -> FloatArray:
    """Return ``value`` as a new float64 1-D array, checking its length and finiteness.

    Raises
    ------
    ValueError
        If the value is not 1-D, has the wrong length, or holds non-finite entries.
    """
    arr = _real_array(name, value, "vector")
    if arr.ndim != 1:
        raise ValueError(f"{name}: expected a 1-D vector, got an array of shape {arr.shape}")
    if size is not None and arr.shape[0] != size:
        raise ValueError(f"{name}: expected length {size}, got length {arr.shape[0]}")
    if finite and not np.all(np.isfinite(arr)):
        bad = np.flatnonzero(~np.isfinite(arr)).tolist()
        raise ValueError(f"{name}: non-finite entries at indices {bad}")
    return arr


def as_matrix(name: str, value: ArrayLike, shape: tuple[int, int]) -> FloatArray:
    """Return ``value`` as a new float64 2-D array of exactly ``shape`` with finite entries."""
    arr = _real_array(name, value, "matrix")
    if arr.shape != shape:
        raise ValueError(f"{name}: expected shape {shape}, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name}: holds non-finite entries")
    return arr


def as_spd_matrix(name: str, value: ArrayLike, size: int) -> FloatArray:
    """Return ``value`` as a symmetric positive-definite ``(size, size)`` float64 matrix."""
    arr = as_matrix(name, value, (size, size))
    scale = max(1.0, float(np.max(np.abs(arr))))
    if not np.allclose(arr, arr.T, rtol=0.0, atol=1e-12 * scale):
        raise ValueError(f"{name}: not symmetric")
    try:
        np.linalg.cholesky(arr)
    except np.linalg.LinAlgError as exc:
        raise ValueError(f"{name}: not positive definite") from exc
    return 0.5 * (arr + arr.T)


def as_positive(name: str, value: float) -> float:
    """Return ``value`` as a finite float > 0 (text, booleans and complex numbers are refused)."""
    out = as_real(name, value)
    if not np.isfinite(out) or out <= 0.0:
        raise ValueError(f"{name}: must be a finite number > 0, got {value!r}")
    return out


def as_nonnegative_int(name: str, value: int) -> int:
    """Return ``value`` as an int >= 0 (booleans and fractional numbers are refused)."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 0:
        raise ValueError(f"{name}: must be an integer >= 0, got {value!r}")
    return int(value)
