"""``sshc synergy show|plot|fit``: inspect a synergy file, plot it, fit one from postures.

Every error (bad arguments, unreadable or malformed files) is one line on stderr naming the place,
with exit status 2 and nothing written.
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import sys
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from sshc._validate import FloatArray
from sshc.cli.arguments import whole_number
from sshc.cli.output import write_text_atomic

__all__ = ["add_parser", "parse_position", "read_postures_csv"]

_PROG = "sshc synergy"


def parse_position(text: str) -> FloatArray:
    """``"X[,Y...]"`` as a finite vector; ``ValueError`` naming the bad entry."""
    values = []
    for i, token in enumerate(text.split(",")):
        try:
            value = float(token)
        except ValueError:
            raise ValueError(f"--position: entry {i + 1} {token.strip()!r} is not a number") from None
        if not np.isfinite(value):
            raise ValueError(f"--position: entry {i + 1} is not finite")
        values.append(value)
    return np.array(values)


def read_postures_csv(path: Path) -> tuple[FloatArray, tuple[str, ...] | None]:
    """Postures ``(S, N)`` from a CSV of numbers, with an optional header row of joint names.

    Raises
    ------
    ValueError
        Naming the file, line and column of a non-numeric or non-finite value or a short row.
    """
    with open(path, encoding="utf-8", newline="") as fh:
        rows = [(i, r) for i, r in enumerate(csv.reader(fh), start=1) if any(c.strip() for c in r)]
    if not rows:
        raise ValueError(f"{path}: empty posture table")
    names: tuple[str, ...] | None = None
    try:
        [float(c) for c in rows[0][1]]
    except ValueError:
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
                value = float(cell)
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

    g = _load(args)
    title = f"{Path(args.file).name}" + (f": {args.table}" if args.table else "")
    fig = roc_curves_figure(g, title) if g.n_controls == 1 and args.table else synergy_ends_figure(g, title)
    save_figure_atomic(args.out, fig)
    print(f"wrote {args.out}")
    return 0


def _fit(args: argparse.Namespace) -> int:
    from sshc.synergy.eigengrasp import write_eigengrasps
    from sshc.synergy.fit import fit_nonlinear, fit_pca

    postures, names = read_postures_csv(args.postures)
    if args.dims > min(postures.shape):
        raise ValueError(f"--dims: {args.dims} exceeds min(postures, joints) = {min(postures.shape)}")
    if args.method == "pca":
        fit = fit_pca(postures, args.dims)
        write_text_atomic(args.out, write_eigengrasps(fit.to_eigengrasps()))
        ratios = ", ".join(f"{r:.3f}" for r in np.cumsum(fit.explained_variance_ratio))
        print(f"wrote {args.out}: {args.dims} eigengrasps, cumulative explained variance {ratios}")
        return 0
    net = fit_nonlinear(postures, args.dims, seed=args.seed, joint_names=names)
    decoded = net.evaluate_batch(net.encode(postures))
    rmse = float(np.sqrt(np.mean((decoded - postures) ** 2)))
    # The decoder's weights (G(z) = mean + scale * (tanh(z w3 + b3) w4 + b4)) and the encoder's.
    arrays = {name: getattr(net, f"_{name}") for name in ("w1", "b1", "w2", "b2", "w3", "b3", "w4", "b4")}
    arrays |= {
        "mean": net._mean,
        "scale": np.array(net._scale),
        "box_lower": net.control_box.lower,
        "box_upper": net.control_box.upper,
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=args.out.parent, prefix=f".{args.out.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as fh:
            np.savez(fh, **arrays)
        os.replace(tmp, args.out)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    print(f"wrote {args.out}: autoencoder decoder M={args.dims}, training RMSE {rmse:.4f} (encoder codes)")
    return 0


def _run(args: argparse.Namespace) -> int:
    handler = {"show": _show, "plot": _plot, "fit": _fit}[args.action]
    try:
        return handler(args)
    except ValueError as exc:
        print(f"{_PROG} {args.action}: {exc}", file=sys.stderr)
        return 2


def add_parser(subparsers: Any) -> None:
    """Register ``sshc synergy`` with its three actions."""
    parser = subparsers.add_parser(
        "synergy", help="show, plot or fit a synergy map", description="Inspect, plot or fit synergy maps."
    )
    actions = parser.add_subparsers(dest="action", required=True, metavar="ACTION")
    show = actions.add_parser("show", help="joint angles of a map at a control-space point")
    show.add_argument("file", type=Path, metavar="FILE", help="ROC tables or GraspIt! eigengrasps")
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
    fit.add_argument("--out", type=Path, required=True, metavar="FILE", help="GraspIt! XML (pca) or .npz")
    parser.set_defaults(func=_run)
