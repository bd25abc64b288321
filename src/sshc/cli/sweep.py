"""``sshc sweep SPEC.toml``: controller settings x scenarios x seeds, on Dask or serially.

Every cell (one settings point, one scenario, one batch of seeds) is one batched job. By default
the cells run on a local Dask cluster with one worker per core (``--workers N``), or on an
existing cluster (``--scheduler tcp://HOST:8786``), or in this process (``--serial``). Results go
to ``DIR/cells/KEY.parquet`` as each cell finishes (one row per cell, seed and metric); a rerun
skips the cells already there, so an interrupted sweep resumes. With a ``[pareto]`` table in the
spec, ``DIR/pareto.png`` and the front are printed. About 0.2-0.8 s of CPU per paper-hand cell
of 10 seeds, 5-30 s per MPL-hand cell. Needs ``pip install 'sshc[sweep]'`` (dask, pyarrow).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from sshc.cli.arguments import GLOSSARY_EPILOG, whole_number
from sshc.cli.progress import add_quiet_argument, progress_bar

__all__ = ["add_driver_arguments", "add_parser", "driver", "format_table"]


def add_driver_arguments(parser: Any) -> None:
    """``--serial``, ``--workers N``, ``--scheduler ADDRESS`` (how the cells run)."""
    group = parser.add_mutually_exclusive_group()
    group.add_argument("--serial", action="store_true", help="run the cells in this process, without Dask")
    group.add_argument(
        "--scheduler",
        metavar="ADDRESS",
        help="an existing Dask scheduler, e.g. tcp://host:8786 (default: local)",
    )
    parser.add_argument(
        "--workers",
        type=whole_number(1),
        metavar="N",
        help="workers of the local cluster (default: the cores)",
    )


def driver(args: argparse.Namespace, store: Any, stage: str) -> Any:
    """``run(cells)``: the chosen driver bound to ``store``, with a progress bar named ``stage``."""
    from sshc.tuning.drivers import run_sweep

    if args.workers is not None and (args.serial or args.scheduler):
        raise ValueError("--workers: only for the local Dask cluster (not with --serial or --scheduler)")

    def run(cells: Any) -> Any:
        with progress_bar(stage, args.quiet) as progress:
            return run_sweep(
                cells,
                store,
                serial=args.serial,
                workers=args.workers,
                scheduler=args.scheduler,
                progress=progress,
            )

    return run


def format_table(header: list[str], rows: list[list[Any]]) -> str:
    """A plain text table: numbers to 4 significant digits, infinity as 'never'."""

    def cell(v: Any) -> str:
        if isinstance(v, bool) or not isinstance(v, float):
            return str(v)
        return "never" if v == float("inf") else "-" if v != v else f"{v:.4g}"

    text = [[cell(v) for v in r] for r in rows]
    widths = [max(len(h), *(len(r[i]) for r in text)) if text else len(h) for i, h in enumerate(header)]
    lines = ["  ".join(h.ljust(w) for h, w in zip(header, widths, strict=True))]
    lines += ["  ".join(c.ljust(w) for c, w in zip(r, widths, strict=True)) for r in text]
    return "\n".join(lines)


def _run(args: argparse.Namespace) -> int:
    from sshc.cli.output import save_figure_atomic
    from sshc.tuning.cells import make_cells
    from sshc.tuning.spec import read_sweep_spec
    from sshc.tuning.store import ResultStore

    spec = read_sweep_spec(args.spec)
    out: Path = args.out
    store = ResultStore(out)
    cells = make_cells(spec)
    result = driver(args, store, "sweep")(cells)
    where = "serial" if args.serial else args.scheduler or "local cluster"
    n_points = len({c.point for c in cells})
    print(
        f"{len(cells)} cells ({n_points} settings points x {len(spec.scenarios)} scenarios x "
        f"{len(spec.seed_chunks())} seed batches): ran {result.ran}, already done {result.skipped}; "
        f"{result.seconds:.1f} s on {where} ({result.workers} workers)"
    )
    if spec.pareto:
        from sshc.plotting.pareto import pareto_figure
        from sshc.tuning.measures import measure_values, parse_measure
        from sshc.tuning.pareto import pareto_front

        measures = [parse_measure(n, spec.hand) for n in spec.pareto]
        values = measure_values(store.read(cells), measures)
        points = list(values)
        matrix = [[values[p][m.name] for m in measures] for p in points]
        front = pareto_front(matrix, [m.higher_is_better for m in measures])
        settings = {c.point: dict(c.settings) for c in cells}
        names = [a.name for a in spec.axes]
        rows = [[points[i], *(settings[points[i]][n] for n in names), *matrix[i]] for i in front]
        print(
            f"Pareto front of {spec.pareto[0]} and {spec.pareto[1]} ({len(front)} of {len(points)} points):"
        )
        print(format_table(["point", *names, *spec.pareto], sorted(rows, key=lambda r: r[len(names) + 1])))
        fig = pareto_figure(
            [r[0] for r in matrix],
            [r[1] for r in matrix],
            front,
            xlabel=spec.pareto[0],
            ylabel=spec.pareto[1],
            title=f"{spec.hand} hand: {len(points)} settings points",
        )
        save_figure_atomic(out / "pareto.png", fig)
        print(f"wrote {out / 'pareto.png'}")
    print(
        f"results: {store.cells} (Parquet, one file per cell)", file=sys.stderr if args.quiet else sys.stdout
    )
    return 0


def add_parser(subparsers: Any) -> None:
    """Register ``sshc sweep SPEC``."""
    parser = subparsers.add_parser(
        "sweep",
        help="evaluate a design of controller settings x scenarios x seeds on Dask (resumable)",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog=GLOSSARY_EPILOG + " The spec format is in docs/tuning-sweeps.md (and sshc.tuning.spec).",
    )
    parser.add_argument("spec", type=Path, metavar="SPEC.toml", help="the sweep specification")
    parser.add_argument(
        "--out", type=Path, default=Path("sshc-sweep"), metavar="DIR", help="results folder (./sshc-sweep)"
    )
    add_driver_arguments(parser)
    add_quiet_argument(parser)
    parser.set_defaults(func=_run)
