"""Load a synergy map from a MiniVIE ROC file or a GraspIt! eigengrasp file, by its root element."""

from __future__ import annotations

import os
import xml.etree.ElementTree as ET
from collections.abc import Sequence

from sshc.synergy.base import SynergyMap
from sshc.synergy.eigengrasp import eigengrasp_synergy, read_eigengrasps
from sshc.synergy.roc import CombinedRocSynergy, Interpolation, RocSynergy, read_roc_tables

__all__ = ["load_synergy"]


def load_synergy(
    path: str | os.PathLike[str],
    *,
    table: str | Sequence[str] | None = None,
    dims: int | None = None,
    interpolation: Interpolation = "linear",
) -> SynergyMap:
    """Build a synergy map from a file, choosing the reader by the XML root element.

    Parameters
    ----------
    path : str or path-like
        A ``<roc_tables>`` or ``<EigenGrasps>`` document.
    table : str or sequence of str, optional
        ROC files only, required there: one table name gives a :class:`RocSynergy`, a sequence of
        names a :class:`CombinedRocSynergy` with one control dimension per table.
    dims : int, optional
        Eigengrasp files only: how many eigengrasps to use; all of them by default.
    interpolation : {"linear", "pchip"}
        ROC files only.

    Returns
    -------
    SynergyMap

    Raises
    ------
    ValueError
        For an unknown root element, a missing or unknown table name, or an option that does not
        apply to the file's kind; the readers' format errors pass through.
    """
    with open(path, encoding="utf-8") as fh:
        text = fh.read()
    try:
        tag = ET.fromstring(text).tag
    except ET.ParseError as exc:
        raise ValueError(f"{os.fspath(path)}: not well-formed XML ({exc})") from None
    if tag == "roc_tables":
        if dims is not None:
            raise ValueError(f"{os.fspath(path)}: dims applies to eigengrasp files, not ROC tables")
        tables = read_roc_tables(text)
        if table is None:
            raise ValueError(f"{os.fspath(path)}: choose a table (or a list of tables) from {list(tables)}")
        names = [table] if isinstance(table, str) else list(table)
        missing = [n for n in names if n not in tables]
        if missing:
            raise ValueError(f"{os.fspath(path)}: no ROC table named {missing}; available: {list(tables)}")
        if isinstance(table, str):
            return RocSynergy(tables[table], interpolation)
        return CombinedRocSynergy([tables[n] for n in names], interpolation)
    if tag == "EigenGrasps":
        if table is not None:
            raise ValueError(f"{os.fspath(path)}: table applies to ROC files, not eigengrasps")
        eg = read_eigengrasps(text)
        return eigengrasp_synergy(eg, eg.n_grasps if dims is None else dims)
    raise ValueError(
        f"{os.fspath(path)}: unknown root element <{tag}>; expected <roc_tables> or <EigenGrasps>"
    )
