"""Where the commands find synergy data: ``--file``, ``--data``, ``$SSHC_DATA``, the built-in space.

The MPL ROC tables (``mpl_gen3_roc.xml``, from MiniVIE) and GraspIt!'s human-hand eigengrasps
(``graspit_human_eigen_cgdb.xml``) belong to other projects and are not shipped with sshc. A
command looks for them, in order, at ``--file PATH`` (``builtin`` names the built-in space), in
``--data DIR``, in ``$SSHC_DATA`` and in ``../shared/data``. The MPL hand falls back to the
project's own space (:mod:`sshc.synergy.builtin`) when no file was asked for explicitly
(``--file`` or ``--data``) and none is found; anything else that is missing is a one-line error
that says what the file is, where it comes from and how to point at it.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path
from typing import Any

from sshc.synergy.builtin import BUILTIN_NAME

__all__ = [
    "DATA_ENV",
    "DEFAULT_DATA",
    "DEFAULT_FILES",
    "DEFAULT_SYNERGY",
    "add_data_arguments",
    "data_folder",
    "resolve_synergy_file",
]

#: The environment variable naming the data folder.
DATA_ENV = "SSHC_DATA"
#: The data folder when neither ``--data`` nor ``$SSHC_DATA`` is given.
DEFAULT_DATA = Path("../shared/data")
#: Default synergy file per hand, inside the data folder.
DEFAULT_FILES = {"mpl": "mpl_gen3_roc.xml", "human20": "graspit_human_eigen_cgdb.xml"}
#: Synergy space per hand when ``--synergy`` is not given.
DEFAULT_SYNERGY = {"mpl": "roc:Power Grasp,Tip Grasp", "human20": "eigen:2"}
_WHAT = {
    "mpl": "the MPL hand's ROC tables (MiniVIE's mpl_gen3_roc.xml, the <roc_tables> XML of the "
    "Johns Hopkins APL MiniVIE project)",
    "human20": "the human hand's eigengrasps (GraspIt!'s graspit_human_eigen_cgdb.xml, the "
    "<EigenGrasps> XML of the GraspIt! simulator)",
}


def data_folder(given: Path | None) -> Path:
    """``given``, else ``$SSHC_DATA``, else ``../shared/data``."""
    if given is not None:
        return given
    env = os.environ.get(DATA_ENV)
    return Path(env) if env else DEFAULT_DATA


def add_data_arguments(parser: Any, file_option: str = "--file") -> None:
    """``--file PATH`` (or ``file_option``) and ``--data DIR``, documented the same way everywhere."""
    parser.add_argument(
        file_option,
        dest="file",
        type=Path,
        metavar="PATH",
        help=f"synergy file ('{BUILTIN_NAME}': the project's own MPL space; default: from --data)",
    )
    parser.add_argument(
        "--data",
        type=Path,
        default=None,
        metavar="DIR",
        help=f"data folder (default: ${DATA_ENV}, else {DEFAULT_DATA}); without data the MPL hand uses "
        "the built-in space",
    )


def resolve_synergy_file(args: argparse.Namespace, hand: str, prog: str) -> Path | None:
    """The synergy file for ``hand``, or ``None`` for the built-in space.

    Raises
    ------
    ValueError
        The file is missing, with what it is, where it comes from and how to point at it.
    """
    file: Path | None = getattr(args, "file", None)
    if file is not None and str(file) == BUILTIN_NAME:
        if hand != "mpl":
            raise ValueError(f"--file {BUILTIN_NAME}: the built-in space is for the MPL hand only")
        return None
    explicit = file is not None or getattr(args, "data", None) is not None
    path = file if file is not None else data_folder(getattr(args, "data", None)) / DEFAULT_FILES[hand]
    if path.is_file():
        return path
    if hand == "mpl" and not explicit:
        print(
            f"{prog}: no {DEFAULT_FILES[hand]} in {path.parent} (set ${DATA_ENV} or --data DIR to use "
            f"MiniVIE's ROC tables): using the built-in MPL space",
            file=sys.stderr,
        )
        return None
    hint = "--file PATH" if file is not None else f"--data DIR or ${DATA_ENV}=DIR (the folder holding it)"
    fallback = f", or --file {BUILTIN_NAME} for the project's own space" if hand == "mpl" else ""
    raise ValueError(
        f"{path}: not found. It should be {_WHAT[hand]}, which sshc does not ship; "
        f"point at it with {hint}{fallback}"
    )


def load_hand_task(
    args: argparse.Namespace, hand: str, spec_text: str, prog: str, interpolation: Any = "linear"
) -> tuple[Any, str]:
    """The :class:`~sshc.scenarios.hands.HandTask` for ``hand`` in the space ``spec_text``, and the
    source it came from (a path, or ``"builtin"``).

    Raises
    ------
    ValueError
        A spec that does not fit the hand, a missing file (see :func:`resolve_synergy_file`), or the
        file's own format error.
    """
    from dataclasses import replace

    from sshc.scenarios.tasks import HAND_FOR_KIND, load_task, mpl_task, parse_synergy_spec
    from sshc.synergy.builtin import builtin_roc_tables

    spec = parse_synergy_spec(spec_text)
    if HAND_FOR_KIND[spec.kind] != hand:
        kind = "roc" if hand == "mpl" else "eigen"
        raise ValueError(f"--synergy {spec_text!r}: the {hand} hand takes '{kind}:' specs")
    path = resolve_synergy_file(args, hand, prog)
    if path is None:
        task = mpl_task(builtin_roc_tables(), spec.tables, interpolation)
        return replace(task, name=task.name.replace("mpl roc:", f"mpl {BUILTIN_NAME}:", 1)), BUILTIN_NAME
    return load_task(path, spec, interpolation), str(path)
