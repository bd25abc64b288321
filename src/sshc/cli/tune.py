"""``sshc tune``: choose the SSHC's settings for a weighted objective under constraints.

``--objective "release_p95=1,drift=0.5"``: measures and weights (``NAME`` alone weighs 1); each
measure is divided by the default controller's value, so the default scores the sum of the
weights and lower is better. ``--constraint "release_p95<=0.25"`` (repeatable; ``<=``, ``<``,
``>=``, ``>``) bounds a measure in its units. Measures: ``release_p95``, ``release_worst``,
``release``, ``drift``, ``jitter``, ``compliance`` (larger is better), ``off_residual``,
``velocity_error`` and ``mismatch`` (paper hand), or ``SCENARIO.METRIC[:mean|median|p95|worst]``.

A Sobol design (``--samples``) of the tuning axes (``q_p_scale``, ``q_v``, ``r_c``, the push
test's threshold, the stall restart's quantile), with the default as one point, runs on the
tuning seeds; a second design (``--refine``) in a box 4x narrower around the best feasible point
follows. Writes ``DIR/tuned.toml`` (the chosen point: a controller configuration that every
command reads with ``--config``), ``DIR/pareto.png`` (the feasible front of the objective's first
two measures), ``DIR/tune.json`` and the cells (``DIR/cells/``, reused by a rerun); then compares
the tuned and the default controller on the held-out seeds and prints the table. The paper hand
with the defaults takes a few minutes on two cores; the MPL hand about 100 s of CPU per point.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import tempfile
from pathlib import Path
from typing import Any

from sshc.cli.arguments import GLOSSARY_EPILOG, whole_number
from sshc.cli.progress import add_quiet_argument
from sshc.cli.sweep import add_driver_arguments, driver, format_table

__all__ = ["add_parser"]


def _write_config(config: Any, path: Path) -> None:
    from sshc.config import write_controller_config

    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    os.close(fd)
    try:
        write_controller_config(config, tmp)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def _run(args: argparse.Namespace) -> int:
    from sshc.cli.output import save_figure_atomic, write_json_atomic
    from sshc.plotting.pareto import pareto_figure
    from sshc.tuning.measures import parse_constraint, parse_objective
    from sshc.tuning.scenarios import HANDS
    from sshc.tuning.search import TuneProblem, heldout, tune
    from sshc.tuning.spec import parse_seeds
    from sshc.tuning.store import ResultStore

    if args.hand not in HANDS:
        raise ValueError(f"--hand: unknown hand {args.hand!r}; known: {', '.join(HANDS)}")
    objective = parse_objective(args.objective, args.hand)
    constraints = tuple(parse_constraint(c, args.hand) for c in args.constraint)
    seeds = parse_seeds(args.seeds, "--seeds")
    held = parse_seeds(args.heldout, "--heldout")
    if set(seeds) & set(held):
        raise ValueError(f"--heldout: shares seeds with --seeds ({sorted(set(seeds) & set(held))[:5]})")
    problem = TuneProblem(
        args.hand,
        objective,
        constraints,
        samples=args.samples,
        refine=args.refine,
        seeds=seeds,
        design_seed=args.design_seed,
    )
    out: Path = args.out
    store = ResultStore(out)
    run = driver(args, store, "tune")
    result = tune(problem, store, run)
    names = [m.name for m in problem.measures]
    axes = [name for name, _ in result.candidates[0].settings]
    cands = result.candidates
    print(f"tuned {args.hand} hand on seeds {args.seeds}: {len(cands)} settings points, {result.cells} cells")
    front_rows = [
        [
            cands[i].point,
            *(v for _, v in cands[i].settings),
            *(cands[i].values[n] for n in names),
            cands[i].score,
        ]
        for i in result.front
    ]
    print(
        f"Pareto front of {', '.join(m.name for m in objective.measures)} among the points meeting "
        f"{', '.join(map(str, constraints)) or 'no constraint'} ({len(result.front)} points):"
    )
    print(format_table(["point", *axes, *names, "objective"], sorted(front_rows, key=lambda r: r[-1])))
    default = cands[result.default]
    payload: dict[str, Any] = {
        "hand": args.hand,
        "objective": args.objective,
        "constraints": [str(c) for c in constraints],
        "seeds": list(seeds),
        "points": [
            {
                "point": c.point,
                "settings": dict(c.settings),
                "values": c.values,
                "objective": c.score,
                "feasible": c.feasible,
            }
            for c in cands
        ],
        "front": [cands[i].point for i in result.front],
        "default": default.point,
        "chosen": None if result.chosen is None else cands[result.chosen].point,
    }
    first = (
        objective.measures[:2]
        if len(objective.measures) >= 2
        else (*objective.measures, *problem.measures[1:2])
    )
    if len(first) == 2:
        from sshc.tuning.pareto import pareto_front

        ok = [i for i, c in enumerate(cands) if c.feasible]
        plane = (
            pareto_front(
                [[cands[i].values[m.name] for m in first] for i in ok], [m.higher_is_better for m in first]
            )
            if ok
            else []
        )
        fig = pareto_figure(
            [c.values[first[0].name] for c in cands],
            [c.values[first[1].name] for c in cands],
            [ok[i] for i in plane],
            xlabel=first[0].name,
            ylabel=first[1].name,
            feasible=[c.feasible for c in cands],
            default=result.default,
            chosen=result.chosen,
            title=f"{args.hand} hand, seeds {args.seeds}",
            front_label="Pareto front (these two)",
        )
        save_figure_atomic(out / "pareto.png", fig)
    if result.chosen is None:
        (out / "tuned.toml").unlink(missing_ok=True)  # a previous run's choice would not be this one's
        write_json_atomic(out / "tune.json", payload)
        raise ValueError(
            f"no settings point meets {', '.join(map(str, constraints))}; see {out / 'tune.json'}"
        )
    chosen = cands[result.chosen]
    _write_config(chosen.config, out / "tuned.toml")
    print(
        f"chosen point {chosen.point}: "
        + ", ".join(f"{k} = {v:.4g}" if isinstance(v, float) else f"{k} = {v}" for k, v in chosen.settings)
    )
    check = heldout(problem, chosen.config, held, store, run)
    rows = [[n, check.default[n], check.tuned[n]] for n in names]
    rows.append(["objective", check.default_score, check.tuned_score])
    rows.append(["meets the constraints", check.default_feasible, check.tuned_feasible])
    print(f"held-out seeds {args.heldout}:")
    print(format_table(["measure", "default", "tuned"], rows))
    payload["heldout"] = dataclasses.asdict(check) if dataclasses.is_dataclass(check) else check._asdict()
    write_json_atomic(out / "tune.json", payload)
    print(f"wrote {out / 'tuned.toml'} (use it with --config), {out / 'pareto.png'}, {out / 'tune.json'}")
    return 0


def add_parser(subparsers: Any) -> None:
    """Register ``sshc tune``."""
    parser = subparsers.add_parser(
        "tune",
        help="tune the SSHC for a weighted objective under constraints; write a --config file (minutes)",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog=GLOSSARY_EPILOG + " docs/tuning-sweeps.md has a worked example and the measured results.",
    )
    parser.add_argument("--hand", default="paper", metavar="HAND", help="paper or mpl (paper)")
    parser.add_argument("--objective", required=True, metavar="TERMS", help='e.g. "release_p95=1,drift=0.5"')
    parser.add_argument(
        "--constraint", action="append", default=[], metavar="C", help='e.g. "release_p95<=0.25" (repeatable)'
    )
    parser.add_argument(
        "--samples", type=whole_number(1), default=32, metavar="N", help="first design's points (32)"
    )
    parser.add_argument(
        "--refine", type=whole_number(0), default=16, metavar="N", help="refinement's points (16)"
    )
    parser.add_argument("--seeds", default="0-9", metavar="A-B", help="tuning seeds (0-9)")
    parser.add_argument("--heldout", default="100-119", metavar="A-B", help="held-out seeds (100-119)")
    parser.add_argument("--design-seed", type=whole_number(0), default=0, metavar="S", help="Sobol seed (0)")
    parser.add_argument("--out", type=Path, default=Path("sshc-tune"), metavar="DIR", help="(./sshc-tune)")
    add_driver_arguments(parser)
    add_quiet_argument(parser)
    parser.set_defaults(func=_run)
