"""Writing results: provenance, atomic single files, a run's outputs as one set.

Every file a command writes carries :func:`provenance` (package version, git commit, command line,
UTC time, Python and NumPy versions): JSON files under the key ``"provenance"``, PNG and GIF files
in their text metadata, XML files in a leading comment, ``.npz`` files as the ``provenance`` array.

A command that writes several files into ``--out DIR`` uses an :class:`OutputSet`: the folder is
checked (and a staging folder ``.DIR.partial-PID-XXXX`` beside it created) before any work, every
file is written into the staging folder, and :meth:`OutputSet.commit` moves them into ``DIR``
together with ``DIR/COMMAND.manifest.json`` (the files of the set, their SHA-256 and the
provenance). The manifest is removed first and written last, so a run killed half way leaves no
manifest beside a mixed set; staging folders and temporary files of killed runs are removed by
the next run.
"""

from __future__ import annotations

import functools
import hashlib
import json
import math
import os
import platform
import re
import shlex
import shutil
import subprocess
import sys
import tempfile
from collections.abc import Mapping
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np

__all__ = [
    "OutputError",
    "OutputSet",
    "check_output_file",
    "jsonable",
    "provenance",
    "record_command",
    "save_figure_atomic",
    "write_bytes_atomic",
    "write_json_atomic",
    "write_text_atomic",
]

_TMP = re.compile(r"^\..+\.(\d+)-[A-Za-z0-9_]+\.tmp$")
_LEGACY_TMP = re.compile(r"^\..+\.[A-Za-z0-9_]{8}\.tmp$")


class OutputError(ValueError):
    """An output path cannot be written; the message names it and says why."""


_COMMAND: list[str] = []


def record_command(argv: list[str]) -> None:
    """Remember the command line (without the program name) that :func:`provenance` reports;
    :func:`sshc.cli.main.main` calls it, otherwise ``sys.argv`` is used."""
    _COMMAND[:] = ["sshc", *argv]


@functools.cache
def git_commit() -> str | None:
    """The commit of the git checkout the package runs from, or ``None`` (installed, or no git)."""
    here = Path(__file__).resolve().parent
    try:
        top = subprocess.run(
            ["git", "-C", str(here), "rev-parse", "--show-toplevel", "HEAD"],
            capture_output=True,
            text=True,
            timeout=5,
            check=True,
        ).stdout.split()
    except (OSError, subprocess.SubprocessError):
        return None
    if len(top) != 2 or not here.is_relative_to(Path(top[0]).resolve()):
        return None
    return top[1]


def provenance() -> dict[str, Any]:
    """Where an output came from: ``package``, ``version``, ``git_commit`` (``None`` unless the
    package runs from a git checkout), ``command`` (the command line), ``utc_time`` (ISO 8601),
    ``python`` and ``numpy`` versions."""
    from sshc import __version__

    return {
        "package": "sshc",
        "version": __version__,
        "git_commit": git_commit(),
        "command": shlex.join(_COMMAND or ["sshc", *sys.argv[1:]]),
        "utc_time": datetime.now(UTC).isoformat(timespec="seconds"),
        "python": platform.python_version(),
        "numpy": np.__version__,
    }


def jsonable(obj: object) -> object:
    """``obj`` with every non-finite float (an event that never happened) as ``None`` and NumPy
    scalars and arrays as Python numbers and lists."""
    if isinstance(obj, np.ndarray):
        return jsonable(obj.tolist())
    if isinstance(obj, np.generic):
        return jsonable(obj.item())
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    if isinstance(obj, Mapping):
        return {str(k): jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [jsonable(v) for v in obj]
    return obj


def _is_alive(pid: int) -> bool:
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except OSError:
        return True
    return True


def _remove_stale_temporaries(folder: Path) -> None:
    """Remove ``.NAME.PID-XXXX.tmp`` files of processes that are gone (and unnamed old ones)."""
    try:
        entries = list(folder.iterdir())
    except OSError:
        return
    for entry in entries:
        match = _TMP.match(entry.name)
        stale = (match is not None and not _is_alive(int(match.group(1)))) or (
            match is None and _LEGACY_TMP.match(entry.name) is not None
        )
        if stale and entry.is_file():
            entry.unlink(missing_ok=True)


def _parent_folder(path: Path) -> Path:
    """Create the folder that will hold ``path``; ``OutputError`` if that is impossible."""
    parent = path.parent
    try:
        parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        blocker = next((p for p in (parent, *parent.parents) if p.exists()), None)
        if blocker is not None and not blocker.is_dir():
            raise OutputError(f"{path}: {blocker} is a file, not a folder") from None
        raise OutputError(f"{path}: cannot create the folder {parent} ({exc.strerror or exc})") from None
    return parent


def check_output_file(path: Path, option: str = "--out") -> None:
    """Check, before any work, that the file ``path`` can be written (a probe file is created in its
    folder and removed)."""
    if path.is_dir():
        raise OutputError(f"{option} {path}: is a folder, expected a file name")
    parent = _parent_folder(path)
    try:
        fd, tmp = _temporary(parent, path.name)
        os.close(fd)
        os.unlink(tmp)
    except OSError as exc:
        raise OutputError(f"{option} {path}: cannot write there ({exc.strerror or exc})") from None
    _remove_stale_temporaries(parent)


@functools.cache
def _file_mode() -> int:
    umask = os.umask(0o022)
    os.umask(umask)
    return 0o666 & ~umask


def _temporary(folder: Path, name: str) -> tuple[int, str]:
    """A temporary file ``.NAME.PID-XXXX.tmp`` in ``folder``, with the permissions of a new file."""
    fd, tmp = tempfile.mkstemp(dir=folder, prefix=f".{name}.{os.getpid()}-", suffix=".tmp")
    os.fchmod(fd, _file_mode())
    return fd, tmp


def write_bytes_atomic(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` via a temporary file and a rename: never half-written."""
    fd, tmp = _temporary(_parent_folder(path), path.name)
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def write_text_atomic(path: Path, text: str) -> None:
    """Write ``text`` (UTF-8) to ``path`` via a temporary file and a rename: never half-written."""
    write_bytes_atomic(path, text.encode("utf-8"))


def write_json_atomic(path: Path, data: object) -> None:
    """Write ``data`` as JSON to ``path`` atomically, with ``"provenance"`` added to a mapping.

    Non-finite floats (an event that never happened) are written as ``null``.
    """
    if isinstance(data, Mapping):
        data = {"provenance": provenance(), **data}
    write_text_atomic(path, json.dumps(jsonable(data), indent=2, allow_nan=False) + "\n")


def _metadata() -> dict[str, str]:
    info = provenance()
    return {"Software": f"sshc {info['version']}", "Description": json.dumps(info)}


def save_figure_atomic(path: Path, fig: Any, dpi: int = 200) -> None:
    """Save the Matplotlib figure ``fig`` as PNG to ``path`` atomically, provenance in its metadata."""
    fd, tmp = _temporary(_parent_folder(path), path.name)
    os.close(fd)
    try:
        fig.savefig(tmp, dpi=dpi, format="png", metadata=_metadata())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    finally:
        import matplotlib.pyplot as plt

        plt.close(fig)


def save_rgb_png(path: Path, rgb: np.ndarray) -> None:
    """Write an RGB frame ``(H, W, 3)`` as PNG atomically (Pillow), provenance in its text chunks."""
    from PIL import Image, PngImagePlugin

    info = PngImagePlugin.PngInfo()
    for key, value in _metadata().items():
        info.add_text(key, value)
    fd, tmp = _temporary(_parent_folder(path), path.name)
    os.close(fd)
    try:
        Image.fromarray(rgb).save(tmp, format="PNG", pnginfo=info)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def save_rgb_gif(path: Path, frames: list[np.ndarray], fps: float = 25.0) -> None:
    """Write RGB frames as a looping GIF atomically (Pillow), provenance in its comment."""
    from PIL import Image

    if not frames:
        raise ValueError("save_rgb_gif: no frames")
    images = [Image.fromarray(f) for f in frames]
    fd, tmp = _temporary(_parent_folder(path), path.name)
    os.close(fd)
    try:
        images[0].save(
            tmp,
            format="GIF",
            save_all=True,
            append_images=images[1:],
            duration=round(1000 / fps),
            loop=0,
            comment=json.dumps(provenance()).encode(),
        )
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


class OutputSet:
    """The files one run writes into a folder, staged beside it and moved into place together.

    Parameters
    ----------
    folder : Path
        The ``--out`` folder (created when needed; other files in it are kept).
    command : str
        Names the manifest, ``folder/COMMAND.manifest.json``.

    Raises
    ------
    OutputError
        At construction, before any work: ``folder`` is a file, or it or the staging folder
        beside it cannot be created.
    """

    def __init__(self, folder: Path, command: str) -> None:
        self.folder = folder
        self.command = command
        self.manifest = folder / f"{command}.manifest.json"
        self._names: list[str] = []
        if folder.exists() and not folder.is_dir():
            raise OutputError(f"--out {folder}: exists and is not a folder")
        parent = _parent_folder(folder)
        self._remove_stale_staging(parent)
        try:
            folder.mkdir(exist_ok=True)
            self.staging = Path(tempfile.mkdtemp(dir=parent, prefix=f".{folder.name}.partial-{os.getpid()}-"))
        except OSError as exc:
            raise OutputError(f"--out {folder}: cannot write there ({exc.strerror or exc})") from None
        _remove_stale_temporaries(folder)

    def _remove_stale_staging(self, parent: Path) -> None:
        pattern = re.compile(rf"^\.{re.escape(self.folder.name)}\.partial-(\d+)-")
        try:
            entries = list(parent.iterdir())
        except OSError:
            return
        for entry in entries:
            match = pattern.match(entry.name)
            if match is not None and entry.is_dir() and not _is_alive(int(match.group(1))):
                shutil.rmtree(entry, ignore_errors=True)

    def path(self, name: str) -> Path:
        """Where to write the set's file ``name`` now (inside the staging folder)."""
        if name not in self._names:
            self._names.append(name)
        return self.staging / name

    def write_json(self, name: str, data: object) -> None:
        write_json_atomic(self.path(name), data)

    def save_figure(self, name: str, fig: Any, dpi: int = 200) -> None:
        save_figure_atomic(self.path(name), fig, dpi)

    @property
    def names(self) -> tuple[str, ...]:
        """The set's file names, in the order they were written."""
        return tuple(self._names)

    def commit(self) -> list[Path]:
        """Move the set into the folder with its manifest; returns the final paths."""
        old: list[str] = []
        if self.manifest.is_file():
            try:
                old = list(json.loads(self.manifest.read_text(encoding="utf-8")).get("files", {}))
            except (OSError, ValueError, AttributeError):
                old = []
            self.manifest.unlink()
        files = {}
        for name in self._names:
            files[name] = hashlib.sha256((self.staging / name).read_bytes()).hexdigest()
        for name in self._names:
            os.replace(self.staging / name, self.folder / name)
        for name in old:
            if name not in files and "/" not in name and not name.startswith("."):
                (self.folder / name).unlink(missing_ok=True)
        write_json_atomic(self.manifest, {"files": files})
        shutil.rmtree(self.staging, ignore_errors=True)
        return [self.folder / name for name in self._names]

    def discard(self) -> None:
        """Remove the staging folder (nothing of this run reaches the folder)."""
        shutil.rmtree(self.staging, ignore_errors=True)

    def __enter__(self) -> OutputSet:
        return self

    def __exit__(self, *exc: object) -> None:
        self.discard()
