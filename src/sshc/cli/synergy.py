"""``sshc synergy show|plot|fit``: inspect a synergy file, plot it, fit one from postures.

Every error (bad arguments, unreadable or malformed files) is one line on stderr naming the place,
with exit status 2 and nothing written. ``fit`` chooses the output format by the suffix of
``--out`` (``.xml``: GraspIt! eigengrasps, PCA only; ``.npz``: the nonlinear map) and writes
nothing that its own readers would refuse.
"""

from __future__ import annotations

import argparse
import csv
import json
import sys
from pathlib import Path
from typing import Any

import numpy as np

from sshc._validate import FloatArray
from sshc.cli.arguments import GLOSSARY_EPILOG, whole_number
from sshc.cli.output import check_output_file, provenance, write_bytes_atomic, write_text_atomic
from sshc.synergy.parsing import parse_float

__all__ = ["FIT_SUFFIXES", "add_parser", "parse_position", "read_postures_csv"]

#: The output format of ``synergy fit`` per suffix of ``--out``, and the methods it can hold.
FIT_SUFFIXES = {".xml": ("pca",), ".npz": ("nonlinear",)}
#: The longest CSV cell read (a number is far shorter).
MAX_CELL = 1000

_PROG = "sshc synergy"


def parse_position(text: str) -> FloatArray:
    """``"X[,Y...]"`` as a finite vector; ``ValueError`` naming the bad entry."""
    values = []
    for i, token in enumerate(text.split(",")):
        try:
            value = parse_float(token)
        except ValueError:
            raise ValueError(f"--position: entry {i + 1} {token.strip()!r} is not a number") from None
        if not np.isfinite(value):
            raise ValueError(f"--position: entry {i + 1} is not finite")
        values.append(value)
    return np.array(values)


def read_postures_csv(path: Path) -> tuple[FloatArray, tuple[str, ...] | None]:
    """Postures ``(S, N)`` from a CSV of numbers, with an optional header row of joint names.

    The first row is a header only when none of its cells is a number; a first row with some
    numbers is data (and a non-number in it an error). Numbers are plain decimal text; UTF-8 with or
    without a byte-order mark.

    Raises
    ------
    ValueError
        Naming the file, line and column of a non-numeric or non-finite value, a short row, an
        over-long cell or text that is not UTF-8.
    OSError
        The file cannot be read.
    """
    with open(path, encoding="utf-8-sig", newline="") as fh:
        reader = csv.reader(fh)
        rows = []
        try:
            for i, r in enumerate(reader, start=1):
                if any(len(c) > MAX_CELL for c in r):
                    raise ValueError(f"{path}, line {i}: a cell longer than {MAX_CELL} characters")
                if any(c.strip() for c in r):
                    rows.append((i, r))
        except csv.Error as exc:
            raise ValueError(f"{path}, line {reader.line_num}: not a CSV table ({exc})") from None
        except UnicodeDecodeError as exc:
            raise ValueError(f"{path}: not UTF-8 text (byte offset {exc.start})") from None
    if not rows:
        raise ValueError(f"{path}: empty posture table")
    names: tuple[str, ...] | None = None
    if not any(_is_number(c) for c in rows[0][1]):
        names = tuple(c.strip() for c in rows[0][1])
        rows = rows[1:]
    width = len(names) if names is not None else len(rows[0][1]) if rows else 0
    data = []
    for line, row in rows:
        if len(row) != width:
            raise ValueError(f"{path}, line {line}: {len(row)} values, expected {width}")
        values = []
        for col, cell in enumerate(row, start=1):
            try:
                value = parse_float(cell)
            except ValueError:
                raise ValueError(
                    f"{path}, line {line}, column {col}: {cell.strip()!r} is not a number"
                ) from None
            if not np.isfinite(value):
                raise ValueError(f"{path}, line {line}, column {col}: value is not finite")
            values.append(value)
        data.append(values)
    if len(data) < 2:
        raise ValueError(f"{path}: needs at least 2 postures, found {len(data)}")
    return np.array(data), names


def _is_number(cell: str) -> bool:
    try:
        parse_float(cell)
    except ValueError:
        return False
    return True


def _load(args: argparse.Namespace) -> Any:
    from sshc.synergy.files import load_synergy

    table = getattr(args, "table", None)
    tables = None if table is None else [t.strip() for t in table.split(",")]
    chosen = tables[0] if tables is not None and len(tables) == 1 else tables
    try:
        return load_synergy(args.file, table=chosen, dims=getattr(args, "dims", None))
    except OSError as exc:
        raise ValueError(f"{args.file}: cannot read ({exc.strerror})") from None
    except ValueError as exc:
        message = str(exc)
        raise ValueError(
            message if message.startswith(str(args.file)) else f"{args.file}: {message}"
        ) from None


def _show(args: argparse.Namespace) -> int:
    g = _load(args)
    p = parse_position(args.position)
    if p.shape[0] != g.n_controls:
        raise ValueError(f"--position: {p.shape[0]} values, the map has M={g.n_controls} control dimensions")
    if not g.control_box.contains(p, tol=1e-12):
        lo, hi = g.control_box.lower.tolist(), g.control_box.upper.tolist()
        raise ValueError(f"--position: {p.tolist()} is outside the control box {lo}..{hi}")
    q = np.asarray(g(p), dtype=np.float64)
    outside = {
        name: float(v)
        for name, v, lo, hi in zip(g.joint_names, q, g.joint_limits.lower, g.joint_limits.upper, strict=True)
        if v < lo or v > hi
    }
    if args.json:
        doc = {"position": p.tolist(), "joints": dict(zip(g.joint_names, q.tolist(), strict=True))}
        print(json.dumps(doc | {"outside_limits": sorted(outside)}, indent=2))
        return 0
    print(f"{g!r} at p = {p.tolist()} (radians)")
    for name, value in zip(g.joint_names, q, strict=True):
        flag = "  (outside joint limits)" if name in outside else ""
        print(f"  {name:18s} {value: .6f}{flag}")
    return 0


def _plot(args: argparse.Namespace) -> int:
    from sshc.cli.output import save_figure_atomic
    from sshc.plotting.hands import roc_curves_figure, synergy_ends_figure

    check_output_file(args.out)
    g = _load(args)
    title = f"{Path(args.file).name}" + (f": {args.table}" if args.table else "")
    fig = roc_curves_figure(g, title) if g.n_controls == 1 and args.table else synergy_ends_figure(g, title)
    save_figure_atomic(args.out, fig)
    print(f"wrote {args.out}")
    return 0


def _fit(args: argparse.Namespace) -> int:
    from sshc.synergy.autoencoder_file import autoencoder_bytes, read_autoencoder
    from sshc.synergy.eigengrasp import read_eigengrasps, write_eigengrasps
    from sshc.synergy.fit import fit_nonlinear, fit_pca

    suffix = args.out.suffix.lower()
    if suffix not in FIT_SUFFIXES:
        raise ValueError(f"--out {args.out}: unknown suffix {suffix!r}; use .xml (pca) or .npz (nonlinear)")
    if args.method not in FIT_SUFFIXES[suffix]:
        wanted = next(s for s, methods in FIT_SUFFIXES.items() if args.method in methods)
        raise ValueError(f"--out {args.out}: a {args.method} fit is written as {wanted}, not {suffix}")
    check_output_file(args.out)
    postures, names = read_postures_csv(args.postures)
    if args.dims > min(postures.shape):
        raise ValueError(f"--dims: {args.dims} exceeds min(postures, joints) = {min(postures.shape)}")
    info = json.dumps(provenance())
    if args.method == "pca":
        with np.errstate(all="ignore"):
            fit = fit_pca(postures, args.dims)
        eg = fit.to_eigengrasps()
        if not (np.all(np.isfinite(eg.eigenvalues)) and np.all(np.isfinite(fit.explained_variance_ratio))):
            raise ValueError(
                f"{args.postures}: the postures' variance overflows (values too large): not written"
            )
        text = write_eigengrasps(eg).replace("?>\n", f"?>\n<!-- sshc {info.replace('--', '- -')} -->\n", 1)
        read_eigengrasps(text)  # what is written must read back
        write_text_atomic(args.out, text)
        ratios = ", ".join(f"{r:.3f}" for r in np.cumsum(fit.explained_variance_ratio))
        print(f"wrote {args.out}: {args.dims} eigengrasps, cumulative explained variance {ratios}")
        return 0
    with np.errstate(all="ignore"):
        net = fit_nonlinear(postures, args.dims, seed=args.seed, joint_names=names)
        decoded = net.evaluate_batch(net.encode(postures))
        rmse = float(np.sqrt(np.mean((decoded - postures) ** 2)))
    if not np.isfinite(rmse):
        raise ValueError(f"{args.postures}: the fit is not finite (values too large?): not written")
    try:
        data = autoencoder_bytes(net, info)
    except ValueError as exc:
        raise ValueError(f"{args.postures}: {exc}") from None
    write_bytes_atomic(args.out, data)
    read_autoencoder(args.out)  # what is written must read back
    print(f"wrote {args.out}: autoencoder decoder M={args.dims}, training RMSE {rmse:.4f} (encoder codes)")
    return 0


def _run(args: argparse.Namespace) -> int:
    handler = {"show": _show, "plot": _plot, "fit": _fit}[args.action]
    try:
        return handler(args)
    except OSError as exc:
        if isinstance(exc, BrokenPipeError):
            raise
        name = exc.filename if exc.filename is not None else "output"
        print(f"{_PROG} {args.action}: {name}: {exc.strerror or exc}", file=sys.stderr)
        return 2
    except ValueError as exc:
        print(f"{_PROG} {args.action}: {exc}", file=sys.stderr)
        return 2


def add_parser(subparsers: Any) -> None:
    """Register ``sshc synergy`` with its three actions."""
    parser = subparsers.add_parser(
        "synergy",
        help="show, plot or fit a synergy map",
        description="Inspect, plot or fit synergy maps.",
        epilog=GLOSSARY_EPILOG,
    )
    actions = parser.add_subparsers(dest="action", required=True, metavar="ACTION")
    show = actions.add_parser("show", help="joint angles of a map at a control-space point")
    show.add_argument(
        "file", type=Path, metavar="FILE", help="ROC tables, GraspIt! eigengrasps or a fitted .npz map"
    )
    which = show.add_mutually_exclusive_group()
    which.add_argument("--table", metavar="NAME", help="ROC table (a comma list superposes several)")
    which.add_argument("--dims", type=whole_number(1), metavar="M", help="eigengrasps to use (all)")
    show.add_argument("--position", required=True, metavar="X[,Y...]", help="control-space point")
    show.add_argument("--json", action="store_true", help="print JSON")
    plot = actions.add_parser("plot", help="joint angles along a ROC table, or eigengrasp end postures")
    plot.add_argument("file", type=Path, metavar="FILE")
    plot.add_argument("--table", metavar="NAME", help="ROC table (required for ROC files)")
    plot.add_argument("--out", type=Path, default=Path("synergy.png"), metavar="PNG", help="(synergy.png)")
    fit = actions.add_parser("fit", help="fit eigengrasps (PCA) or a nonlinear map to postures")
    fit.add_argument("postures", type=Path, metavar="POSTURES.csv", help="rows of joint angles, rad")
    fit.add_argument("--dims", type=whole_number(1), required=True, metavar="M")
    fit.add_argument("--method", choices=("pca", "nonlinear"), default="pca", help="(pca)")
    fit.add_argument("--seed", type=int, default=0, metavar="S", help="nonlinear fit seed (0)")
    fit.add_argument(
        "--out",
        type=Path,
        required=True,
        metavar="FILE",
        help="FILE.xml (GraspIt! eigengrasps, pca) or FILE.npz (nonlinear)",
    )
    parser.set_defaults(func=_run)
