"""Load a synergy map from a MiniVIE ROC file, a GraspIt! eigengrasp file (by the XML root element)
or a fitted autoencoder map (an ``.npz`` archive from ``sshc synergy fit --method nonlinear``)."""

from __future__ import annotations

import os
from collections.abc import Sequence

from sshc.synergy.base import SynergyMap
from sshc.synergy.eigengrasp import eigengrasp_synergy, read_eigengrasps
from sshc.synergy.roc import CombinedRocSynergy, Interpolation, RocSynergy, read_roc_tables
from sshc.synergy.xmlsource import read_xml

_ZIP_MAGIC = b"PK\x03\x04"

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
        A ``<roc_tables>`` or ``<EigenGrasps>`` document (read and parsed once; its encoding from a
        byte-order mark or the XML declaration), or an autoencoder ``.npz`` archive.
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
    with open(path, "rb") as fh:
        is_zip = fh.read(4) == _ZIP_MAGIC
    if is_zip:
        from sshc.synergy.autoencoder_file import read_autoencoder

        if table is not None or dims is not None:
            raise ValueError(f"{os.fspath(path)}: table and dims do not apply to a fitted autoencoder map")
        return read_autoencoder(path)
    text = read_xml(path, os.fspath(path))
    tag = text.tag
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
