"""GraspIt! eigengrasp files and the linear synergy maps built from them.

An eigengrasp file (root ``<EigenGrasps dimensions="D">``) holds K directions in the D-dimensional
joint space (``<EG><DimVals d0=.. d{D-1}=../></EG>``), each optionally with an amplitude range
``<Limits min max>`` and an ``<EigenValue value>``, and an ``<ORIGIN>`` posture. The posture at
amplitudes ``a`` is ``ORIGIN + sum_i a_i EG_i``: a :class:`~sshc.synergy.linear.LinearSynergy`.
"""

from __future__ import annotations

import math
import os
import re
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from typing import Literal

import numpy as np

from sshc._validate import FloatArray, as_vector
from sshc.synergy.base import Box
from sshc.synergy.linear import LinearSynergy
from sshc.synergy.parsing import parse_float, parse_int
from sshc.synergy.xmlsource import XmlSource, parse_root

__all__ = [
    "HUMAN_HAND_JOINT_NAMES",
    "HUMAN_HAND_RANGES_DEG",
    "HUMAN_HAND_RANGES_RAD",
    "EigenGraspFormatError",
    "EigenGraspSet",
    "eigengrasp_synergy",
    "human_hand_limits_box",
    "read_eigengrasps",
    "write_eigengrasps",
]

#: Joints of GraspIt!'s 20-DoF human hand model, d0..d19. The data does not name the four thumb
#: joints, so they are numbered from the base.
HUMAN_HAND_JOINT_NAMES: tuple[str, ...] = (
    "index_abd",
    "index_mcp",
    "index_pip",
    "index_dip",
    "middle_abd",
    "middle_mcp",
    "middle_pip",
    "middle_dip",
    "ring_abd",
    "ring_mcp",
    "ring_pip",
    "ring_dip",
    "little_abd",
    "little_mcp",
    "little_pip",
    "little_dip",
    "thumb_1",
    "thumb_2",
    "thumb_3",
    "thumb_4",
)

#: Joint ranges ``(min, max)`` of that model in degrees, d0..d19.
HUMAN_HAND_RANGES_DEG: tuple[tuple[float, float], ...] = (
    (-20.0, 20.0),
    (-10.0, 90.0),
    (-10.0, 90.0),
    (-10.0, 90.0),
    (-10.0, 10.0),
    (-10.0, 90.0),
    (-10.0, 90.0),
    (-10.0, 90.0),
    (-20.0, 20.0),
    (-10.0, 90.0),
    (-10.0, 90.0),
    (-10.0, 90.0),
    (-30.0, 30.0),
    (-10.0, 90.0),
    (-10.0, 90.0),
    (-10.0, 90.0),
    (-10.0, 70.0),
    (-50.0, 25.0),
    (0.0, 90.0),
    (0.0, 100.0),
)

#: The same ranges in radians.
HUMAN_HAND_RANGES_RAD: tuple[tuple[float, float], ...] = tuple(
    (math.radians(lo), math.radians(hi)) for lo, hi in HUMAN_HAND_RANGES_DEG
)

#: ``d0``, ``d1``, ...: no leading zeros, so that ``d00`` cannot stand for ``d0``.
_DIM_ATTR = re.compile(r"d(0|[1-9][0-9]*)")


class EigenGraspFormatError(ValueError):
    """An eigengrasp file is malformed; the message names the element and attribute."""


def human_hand_limits_box() -> Box:
    """The 20-DoF human hand's joint ranges as a :class:`Box` in radians."""
    r = np.array(HUMAN_HAND_RANGES_RAD)
    return Box(r[:, 0].copy(), r[:, 1].copy())


@dataclass(frozen=True, eq=False)
class EigenGraspSet:
    """K eigengrasps in a D-dimensional joint space.

    Attributes
    ----------
    origin : ndarray, shape (D,)
        Posture at zero amplitude.
    directions : ndarray, shape (K, D)
        Row i is eigengrasp i.
    eigenvalues : ndarray, shape (K,)
        NaN where the file gives none.
    limits : ndarray, shape (K, 2)
        Amplitude range ``(min, max)`` per eigengrasp; a NaN row where the file gives none.
    """

    origin: FloatArray
    directions: FloatArray
    eigenvalues: FloatArray
    limits: FloatArray

    def __post_init__(self) -> None:
        origin = as_vector("EigenGraspSet.origin", self.origin)
        d = np.array(self.directions, dtype=np.float64)
        if d.ndim != 2 or d.shape[1] != origin.shape[0] or d.shape[0] < 1:
            expected = f"(K>=1, {origin.shape[0]})"
            raise ValueError(f"EigenGraspSet.directions: expected shape {expected}, got {d.shape}")
        if not np.all(np.isfinite(d)):
            raise ValueError("EigenGraspSet.directions: holds non-finite entries")
        k = d.shape[0]
        ev = as_vector("EigenGraspSet.eigenvalues", self.eigenvalues, k, finite=False)
        lim = np.array(self.limits, dtype=np.float64)
        if lim.shape != (k, 2):
            raise ValueError(f"EigenGraspSet.limits: expected shape {(k, 2)}, got {lim.shape}")
        given = ~np.isnan(lim)
        if np.any(given[:, 0] != given[:, 1]) or np.any(np.isinf(lim)) or np.any(lim[:, 0] > lim[:, 1]):
            raise ValueError("EigenGraspSet.limits: each row must be finite (min <= max) or all NaN")
        for arr in (origin, d, ev, lim):
            arr.flags.writeable = False
        object.__setattr__(self, "origin", origin)
        object.__setattr__(self, "directions", d)
        object.__setattr__(self, "eigenvalues", ev)
        object.__setattr__(self, "limits", lim)

    @property
    def n_dims(self) -> int:
        """D, the joint-space dimension."""
        return int(self.origin.shape[0])

    @property
    def n_grasps(self) -> int:
        """K, the number of eigengrasps."""
        return int(self.directions.shape[0])

    def __repr__(self) -> str:
        return f"EigenGraspSet(K={self.n_grasps}, D={self.n_dims})"


def _number(elem: ET.Element, attr: str, where: str) -> float | None:
    raw = elem.get(attr)
    if raw is None:
        return None
    try:
        value = parse_float(raw)
    except ValueError:
        raise EigenGraspFormatError(f"{where}: {attr}={raw!r} is not a number") from None
    if not math.isfinite(value):
        raise EigenGraspFormatError(f"{where}: {attr}={raw!r} is not finite")
    return value


def _one(elem: ET.Element, tag: str, where: str) -> ET.Element | None:
    found = elem.findall(tag)
    if len(found) > 1:
        raise EigenGraspFormatError(f"{where}: more than one <{tag}>")
    return found[0] if found else None


def _dim_vals(elem: ET.Element, n: int, where: str) -> FloatArray:
    if len(elem.attrib) < n:
        # Checked before allocating: a file cannot make the reader allocate more than it holds.
        given = set(elem.attrib)
        first = next(i for i in range(len(given) + 1) if f"d{i}" not in given)
        raise EigenGraspFormatError(
            f"{where} <DimVals>: missing d{first} ({n - len(given)} missing of dimensions={n})"
        )
    values = np.full(n, np.nan)
    for attr in elem.attrib:
        match = _DIM_ATTR.fullmatch(attr)
        if match is None or int(match.group(1)) >= n:
            raise EigenGraspFormatError(f"{where} <DimVals>: unexpected attribute {attr!r} (dimensions={n})")
        value = _number(elem, attr, f"{where} <DimVals>")
        values[int(match.group(1))] = np.nan if value is None else value
    missing = np.flatnonzero(np.isnan(values)).tolist()
    if missing:
        raise EigenGraspFormatError(f"{where} <DimVals>: missing d{missing[0]} ({len(missing)} missing)")
    return values


def read_eigengrasps(source: XmlSource) -> EigenGraspSet:
    """Read a GraspIt! ``<EigenGrasps>`` document.

    Parameters
    ----------
    source : str, bytes, path-like or xml.etree.ElementTree.Element
        A file path, the XML text itself (a string starting with ``<`` after whitespace, or bytes;
        the encoding from a byte-order mark or the XML declaration, else UTF-8), or a parsed root.
        Attribute values may carry stray whitespace; numbers are plain decimal text (``1_4`` is
        refused) and the dimension attributes are ``d0``, ``d1``, ... exactly (``d00`` is refused).
        ``dimensions`` is checked against the values present before anything is allocated.
        ``<Limits>`` and ``<EigenValue>`` are optional;
        a missing or empty ``<ORIGIN>`` (or one without ``<DimVals>``) means the origin is all zeros.

    Returns
    -------
    EigenGraspSet

    Raises
    ------
    EigenGraspFormatError
        Naming the ``<EG>`` (0-based) and attribute: XML that is not well-formed, a wrong root tag,
        a missing or non-integer ``dimensions``, no ``<EG>``, a missing, extra or non-numeric ``dK``,
        a ``<Limits>`` without both ``min`` and ``max`` or with ``min > max``, repeated elements.
    """
    root = parse_root(source, "EigenGrasps", EigenGraspFormatError, "eigengrasps")
    raw = root.get("dimensions")
    try:
        n = parse_int(raw or "")
    except ValueError:
        raise EigenGraspFormatError(f"<EigenGrasps>: dimensions={raw!r} is not an integer") from None
    if n < 1:
        raise EigenGraspFormatError(f"<EigenGrasps>: dimensions={raw!r} must be >= 1")
    egs = root.findall("EG")
    if not egs:
        raise EigenGraspFormatError("<EigenGrasps>: no <EG>")
    directions, eigenvalues, limits = [], [], []
    for i, eg in enumerate(egs):
        where = f"<EG> #{i}"
        dims = _one(eg, "DimVals", where)
        if dims is None:
            raise EigenGraspFormatError(f"{where}: missing <DimVals>")
        directions.append(_dim_vals(dims, n, where))
        ev = _one(eg, "EigenValue", where)
        value = None if ev is None else _number(ev, "value", f"{where} <EigenValue>")
        eigenvalues.append(np.nan if value is None else value)
        lim = _one(eg, "Limits", where)
        if lim is None:
            limits.append((np.nan, np.nan))
            continue
        lo, hi = _number(lim, "min", f"{where} <Limits>"), _number(lim, "max", f"{where} <Limits>")
        if lo is None or hi is None:
            raise EigenGraspFormatError(f"{where} <Limits>: needs both min and max")
        if lo > hi:
            raise EigenGraspFormatError(f"{where} <Limits>: min={lo} > max={hi}")
        limits.append((lo, hi))
    origin_elem = _one(root, "ORIGIN", "<EigenGrasps>")
    origin_dims = None if origin_elem is None else _one(origin_elem, "DimVals", "<ORIGIN>")
    origin = np.zeros(n) if origin_dims is None else _dim_vals(origin_dims, n, "<ORIGIN>")
    return EigenGraspSet(origin, np.array(directions), np.array(eigenvalues), np.array(limits))


def _dim_vals_xml(values: FloatArray) -> str:
    return "<DimVals " + " ".join(f'd{j}="{float(v)!r}"' for j, v in enumerate(values)) + "/>"


def write_eigengrasps(eg_set: EigenGraspSet, path: str | os.PathLike[str] | None = None) -> str:
    """Write an :class:`EigenGraspSet` as a GraspIt! ``<EigenGrasps>`` document.

    Numbers are written with Python's shortest round-trip representation, so reading the text back
    gives identical arrays. NaN eigenvalues and NaN limit rows are left out.

    Parameters
    ----------
    eg_set : EigenGraspSet
    path : str or path-like, optional
        Also write the text to this file.

    Returns
    -------
    str
        The XML text.
    """
    lines = ['<?xml version="1.0" ?>', f'<EigenGrasps dimensions="{eg_set.n_dims}">']
    for i in range(eg_set.n_grasps):
        lines.append("\t<EG>")
        if not np.isnan(eg_set.eigenvalues[i]):
            lines.append(f'\t\t<EigenValue value="{float(eg_set.eigenvalues[i])!r}"/>')
        lo, hi = eg_set.limits[i]
        if not np.isnan(lo):
            lines.append(f'\t\t<Limits min="{float(lo)!r}" max="{float(hi)!r}"/>')
        lines.append("\t\t" + _dim_vals_xml(eg_set.directions[i]))
        lines.append("\t</EG>")
    lines += ["\t<ORIGIN>", "\t\t" + _dim_vals_xml(eg_set.origin), "\t</ORIGIN>", "</EigenGrasps>", ""]
    text = "\n".join(lines)
    if path is not None:
        with open(path, "w", encoding="utf-8") as fh:
            fh.write(text)
    return text


AmplitudeDefault = Literal["projection", "reach"]


def _default_amplitudes(
    origin: FloatArray, direction: FloatArray, joints: Box, rule: AmplitudeDefault | tuple[float, float]
) -> tuple[float, float]:
    if not isinstance(rule, str):
        lo, hi = float(rule[0]), float(rule[1])
        if not (math.isfinite(lo) and math.isfinite(hi) and lo <= hi):
            raise ValueError(f"default_amplitude_box: expected finite (min, max), min <= max, got {rule!r}")
        return lo, hi
    norm2 = float(direction @ direction)
    if norm2 == 0.0:
        raise ValueError("eigengrasp: a zero direction has no amplitude range")
    to_lo, to_hi = joints.lower - origin, joints.upper - origin
    if rule == "projection":
        # Range of the least-squares amplitude e.(q - origin)/|e|^2 over all q in the joint box.
        a, b = direction * to_lo, direction * to_hi
        return float(np.minimum(a, b).sum() / norm2), float(np.maximum(a, b).sum() / norm2)
    if rule == "reach":
        # Largest interval of a with origin + a e inside the joint box (empty if the origin is outside).
        moving = direction != 0.0
        ends = np.stack([to_lo[moving] / direction[moving], to_hi[moving] / direction[moving]])
        lo, hi = float(np.max(np.min(ends, axis=0))), float(np.min(np.max(ends, axis=0)))
        if lo > hi:
            raise ValueError("eigengrasp: 'reach' amplitude range is empty (origin outside the joint limits)")
        return lo, hi
    raise ValueError(f"default_amplitude_box: expected 'projection', 'reach' or (min, max), got {rule!r}")


def eigengrasp_synergy(
    eg_set: EigenGraspSet,
    n_dims: int,
    joint_limits_box: Box | None = None,
    default_amplitude_box: AmplitudeDefault | tuple[float, float] = "projection",
    joint_names: tuple[str, ...] | None = None,
) -> LinearSynergy:
    """A linear synergy map from the first ``n_dims`` eigengrasps: ``q = origin + E_M^T a``.

    Parameters
    ----------
    eg_set : EigenGraspSet
    n_dims : int
        M, how many eigengrasps to use (1..K).
    joint_limits_box : Box, optional
        Joint limits of the hand; for D = 20 the human hand ranges by default.
    default_amplitude_box : {"projection", "reach"} or (min, max)
        Amplitude range for eigengrasps whose limits the file does not give. ``"projection"``
        (default): the range of the least-squares amplitude ``e.(q - origin) / |e|^2`` over all
        postures q inside the joint limits, so every reachable posture's projection fits.
        ``"reach"``: the amplitudes for which ``origin + a e`` itself stays inside the joint limits.
        A ``(min, max)`` pair applies the same range to each.
    joint_names : tuple of str, optional
        D names; the human hand names by default for D = 20.

    Returns
    -------
    LinearSynergy
        Control box: the amplitude ranges, shape ``(M,)``; weights ``(D, M)``.
    """
    m = int(n_dims)
    if not 1 <= m <= eg_set.n_grasps:
        raise ValueError(f"n_dims: must be in 1..{eg_set.n_grasps}, got {n_dims!r}")
    d = eg_set.n_dims
    if joint_limits_box is None:
        if d != len(HUMAN_HAND_JOINT_NAMES):
            raise ValueError(f"joint_limits_box: required for a {d}-dimensional joint space")
        joint_limits_box = human_hand_limits_box()
    if joint_names is None and d == len(HUMAN_HAND_JOINT_NAMES):
        joint_names = HUMAN_HAND_JOINT_NAMES
    bounds = np.empty((m, 2))
    for i in range(m):
        if np.isnan(eg_set.limits[i, 0]):
            bounds[i] = _default_amplitudes(
                eg_set.origin, eg_set.directions[i], joint_limits_box, default_amplitude_box
            )
        else:
            bounds[i] = eg_set.limits[i]
    return LinearSynergy(
        eg_set.origin,
        eg_set.directions[:m].T,
        Box(bounds[:, 0], bounds[:, 1]),
        joint_limits_box,
        joint_names,
    )
