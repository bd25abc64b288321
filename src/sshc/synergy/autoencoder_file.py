"""The ``.npz`` file of a fitted :class:`~sshc.synergy.fit.AutoencoderSynergy` (``sshc synergy fit
--method nonlinear``): writing it, and reading it back as a synergy map.

The archive holds the decoder's and encoder's weights (``w1, b1, w2, b2, w3, b3, w4, b4``), the
posture ``mean`` and ``scale``, the control box (``box_lower``, ``box_upper``), the joint limits
(``limits_lower``, ``limits_upper``), the ``joint_names`` and a ``format`` marker; every array is
numeric or text (read without pickle), and every shape and value is checked on reading.
"""

from __future__ import annotations

import io
import os
import zipfile
from typing import Any

import numpy as np

from sshc.synergy.autoencoder import AutoencoderSynergy
from sshc.synergy.base import Box

__all__ = ["AUTOENCODER_FORMAT", "AutoencoderFileError", "autoencoder_bytes", "read_autoencoder"]

#: The ``format`` entry of the archive.
AUTOENCODER_FORMAT = "sshc-autoencoder-synergy/1"
_WEIGHTS = ("w1", "b1", "w2", "b2", "w3", "b3", "w4", "b4")


class AutoencoderFileError(ValueError):
    """An autoencoder ``.npz`` file is malformed; the message names the entry."""


def autoencoder_bytes(net: AutoencoderSynergy, provenance: str = "") -> bytes:
    """The ``.npz`` archive of ``net`` as bytes (``provenance``: optional JSON text stored with it).

    Raises
    ------
    ValueError
        If any weight, the mean, the scale or the control box is not finite: such a map is not
        written.
    """
    arrays: dict[str, Any] = {
        name: np.asarray(getattr(net, f"_{name}"), dtype=np.float64) for name in _WEIGHTS
    }
    arrays |= {
        "mean": np.asarray(net._mean, dtype=np.float64),
        "scale": np.array(float(net._scale)),
        "box_lower": np.asarray(net.control_box.lower, dtype=np.float64),
        "box_upper": np.asarray(net.control_box.upper, dtype=np.float64),
    }
    bad = [name for name, a in arrays.items() if not np.all(np.isfinite(a))]
    if bad or not float(net._scale) > 0:
        raise ValueError(f"the fitted map has non-finite values in {bad or ['scale']}: not written")
    limits = net.joint_limits
    arrays |= {
        "format": np.array(AUTOENCODER_FORMAT),
        "limits_lower": limits.lower,
        "limits_upper": limits.upper,
        "joint_names": np.array(list(net.joint_names), dtype=str),
        "provenance": np.array(provenance),
    }
    buffer = io.BytesIO()
    np.savez(buffer, **arrays)
    return buffer.getvalue()


def _array(data: np.lib.npyio.NpzFile, name: str, where: str, ndim: int) -> np.ndarray:
    if name not in data.files:
        raise AutoencoderFileError(f"{where}: missing entry {name!r}")
    try:
        a = np.asarray(data[name], dtype=np.float64)
    except (ValueError, TypeError):
        raise AutoencoderFileError(f"{where}: entry {name!r} is not numeric") from None
    if a.ndim != ndim:
        raise AutoencoderFileError(f"{where}: entry {name!r} has {a.ndim} dimensions, expected {ndim}")
    if name not in ("limits_lower", "limits_upper") and not np.all(np.isfinite(a)):
        raise AutoencoderFileError(f"{where}: entry {name!r} holds non-finite values")
    return a


def read_autoencoder(path: str | os.PathLike[str]) -> AutoencoderSynergy:
    """Read a map written by :func:`autoencoder_bytes` (``sshc synergy fit --method nonlinear``).

    Raises
    ------
    AutoencoderFileError
        One line naming the file and the entry: not an ``.npz`` archive, a different format,
        missing or non-numeric entries, shapes that do not chain, non-finite values.
    OSError
        The file cannot be read.
    """
    where = os.fspath(path)
    try:
        data = np.load(path, allow_pickle=False)
    except (zipfile.BadZipFile, ValueError, EOFError) as exc:
        raise AutoencoderFileError(f"{where}: not an .npz archive ({exc})") from None
    if not isinstance(data, np.lib.npyio.NpzFile):
        raise AutoencoderFileError(f"{where}: a single array, not an .npz archive of a fitted map")
    with data:
        marker = str(data["format"]) if "format" in data.files else None
        if marker != AUTOENCODER_FORMAT:
            raise AutoencoderFileError(f"{where}: format {marker!r}, expected {AUTOENCODER_FORMAT!r}")
        w = [_array(data, name, where, 2 if name.startswith("w") else 1) for name in _WEIGHTS]
        mean = _array(data, "mean", where, 1)
        scale = float(_array(data, "scale", where, 0))
        lo, hi = _array(data, "box_lower", where, 1), _array(data, "box_upper", where, 1)
        jl, ju = _array(data, "limits_lower", where, 1), _array(data, "limits_upper", where, 1)
        names = [str(n) for n in data["joint_names"]] if "joint_names" in data.files else None
    n, m = mean.shape[0], w[2].shape[1]
    chain = [
        ("w1", w[0].shape, (n, w[1].shape[0])),
        ("w2", w[2].shape, (w[1].shape[0], w[3].shape[0])),
        ("w3", w[4].shape, (m, w[5].shape[0])),
        ("w4", w[6].shape, (w[5].shape[0], w[7].shape[0])),
    ]
    for name, shape, expected in chain:
        if shape != expected:
            raise AutoencoderFileError(f"{where}: entry {name!r} has shape {shape}, expected {expected}")
    if w[7].shape[0] != n or lo.shape != (m,) or hi.shape != (m,) or jl.shape != (n,) or ju.shape != (n,):
        raise AutoencoderFileError(f"{where}: the box, limits and output sizes do not match M={m}, N={n}")
    if not scale > 0 or np.any(lo > hi) or np.any(jl > ju):
        raise AutoencoderFileError(f"{where}: scale must be > 0 and every box lower <= upper")
    if names is not None and len(names) != n:
        raise AutoencoderFileError(f"{where}: {len(names)} joint names for N={n} joints")
    return AutoencoderSynergy(w, mean, scale, Box(lo, hi), Box(jl, ju), names)
