"""``sshc long-sessions``: minutes of rest under noise, pushes at random times, grasp cycles.

For one hand (``--hand paper``, the paper's three-finger hand; ``mpl`` or ``human20``, the 20-joint
hands, read as ``sshc evaluate`` reads them) and each feedback noise sd, runs the default SSHC
(``sshc``, with the rest model), the SSHC with the displacement test at rest in its place
(``sshc_push``, the default before the rest model) and the paper's filter alone through the sessions
of :mod:`sshc.scenarios.long_sessions` (``--trials`` members each), and the along push and the
release as per-trial distributions. ``--encoder-table`` takes the joint-encoder noise levels
0.005, 0.02 and 0.05 rad (on the paper's hand, their equivalents in its units beside its own
noise). Writes ``DIR/metrics.json``, ``DIR/wander.png`` and ``DIR/restarts.png``. Takes long: a
30-minute rest is 90 000 steps per controller.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path
from typing import Any

import numpy as np

from sshc.cli.arguments import positive_float, whole_number
from sshc.cli.data import add_data_arguments, load_hand_task
from sshc.cli.progress import add_quiet_argument
from sshc.features.rest import RestHold

__all__ = ["add_parser"]

_PROG = "sshc long-sessions"
_SYNERGY = {"mpl": "roc:Power Grasp,Tip Grasp", "human20": "eigen:2"}
ENCODER_SDS = (0.005, 0.02, 0.05)


def _noise_levels(args: argparse.Namespace) -> tuple[float, ...]:
    from sshc.scenarios.long_study import PAPER_UNITS_PER_RAD

    if args.noise_sd:
        return tuple(args.noise_sd)
    if args.hand == "paper":
        own = (float(np.sqrt(0.3)),)
        return own + tuple(sd * PAPER_UNITS_PER_RAD for sd in ENCODER_SDS) if args.encoder_table else own
    return ENCODER_SDS if args.encoder_table else (0.02,)


def _run(args: argparse.Namespace) -> int:
    from sshc.cli.output import OutputSet
    from sshc.plotting.long_sessions import restarts_figure, wander_figure
    from sshc.scenarios.long_study import (
        LONG_CONTROLLERS,
        LongSessionConfig,
        paper_study_hand,
        run_long_sessions,
        task_study_hand,
    )

    config = LongSessionConfig(
        seed=args.seed,
        trials=args.trials,
        rest_minutes=tuple(args.rest_minutes),
        push_minutes=args.push_minutes,
        cycles=args.cycles,
        rest_threshold=args.rest_threshold,
    )
    if args.hand == "paper":
        hand, source = paper_study_hand(), "paper"
    else:
        task, source = load_hand_task(args, args.hand, _SYNERGY[args.hand], _PROG)
        hand = task_study_hand(task)
    controllers = tuple(args.controllers) if args.controllers else LONG_CONTROLLERS
    levels = _noise_levels(args)
    start = time.perf_counter()

    def say(label: str) -> None:
        if not args.quiet:
            print(f"[{time.perf_counter() - start:7.0f} s] {label}", flush=True)

    with OutputSet(args.out, "long-sessions") as outputs:
        results = run_long_sessions(
            config,
            hand,
            levels,
            controllers=controllers,
            sessions=not args.no_sessions,
            claims=not args.no_claims,
            progress=say,
        )
        header: dict[str, Any] = {"hand": args.hand, "file": source, "noise_sds": list(levels)}
        if config.rest_minutes:
            outputs.save_figure("wander.png", wander_figure(results, hand.name))
            outputs.save_figure("restarts.png", restarts_figure(results, hand.name))
        outputs.write_json("metrics.json", {"config": header | config.as_dict(), "results": results})
        outputs.commit()
    print(f"wrote {args.out / 'metrics.json'} and figures ({time.perf_counter() - start:.0f} s)")
    return 0


def add_parser(subparsers: Any) -> None:
    """Register ``sshc long-sessions``."""
    parser = subparsers.add_parser(
        "long-sessions",
        help="minutes of rest, pushes at random times and grasp cycles, with per-trial tails (long)",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--hand", choices=("paper", "mpl", "human20"), default="paper", help="(paper)")
    add_data_arguments(parser)
    parser.add_argument(
        "--out", type=Path, default=Path("sshc-long-sessions"), metavar="DIR", help="(./sshc-long-sessions)"
    )
    parser.add_argument("--trials", type=whole_number(1), default=100, metavar="N", help="(100)")
    parser.add_argument("--seed", type=whole_number(0), default=0, metavar="S", help="(0)")
    parser.add_argument(
        "--noise-sd",
        type=positive_float,
        nargs="+",
        metavar="SD",
        help="feedback noise sds (the hand's units)",
    )
    parser.add_argument("--encoder-table", action="store_true", help="the joint-encoder noise levels")
    parser.add_argument(
        "--rest-minutes",
        type=positive_float,
        nargs="*",
        default=[5.0, 30.0],
        metavar="MIN",
        help="(5 30; none: no rest session)",
    )
    parser.add_argument("--push-minutes", type=positive_float, default=5.0, metavar="MIN", help="(5)")
    parser.add_argument("--cycles", type=whole_number(1), default=8, metavar="N", help="grasp cycles (8)")
    parser.add_argument(
        "--controllers", nargs="+", choices=("sshc", "sshc_push", "filter"), help="(all three)"
    )
    parser.add_argument(
        "--rest-threshold",
        type=positive_float,
        default=RestHold().threshold,
        metavar="H",
        help=f"the rest model's push-test threshold, nats ({RestHold().threshold:g})",
    )
    parser.add_argument("--no-sessions", action="store_true", help="no pushed rest nor grasp cycles")
    parser.add_argument("--no-claims", action="store_true", help="no along push nor release trials")
    add_quiet_argument(parser)
    parser.set_defaults(func=_run)
