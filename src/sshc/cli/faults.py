"""``sshc faults``: the fault-injection study of the fault-tolerant SSHC.

``--hand paper`` (the default) runs it on the paper's three-finger hand; ``--hand mpl`` (``--synergy
'roc:NAME[,NAME...]'``, default ``'roc:Power Grasp,Tip Grasp'``) and ``--hand human20``
(``--synergy eigen:M``, default ``eigen:2``) on a 20-joint hand, reading the synergy file from
``--file`` or ``--data`` as ``sshc evaluate`` does (the MPL hand falls back to the built-in space
when no data is found). Takes about 75 s on the paper's hand with the default 3 trials (longer on
a loaded machine: 49 s measured for ``--trials 1``), a few minutes on a 20-joint hand.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["add_parser"]


def _run(args: argparse.Namespace) -> int:
    if args.hand != "paper":
        from sshc.cli.hand_faults import run_hand

        return run_hand(args)
    if args.synergy is not None or args.file is not None:
        print("sshc faults: --synergy and --file need --hand mpl or --hand human20", file=sys.stderr)
        return 2
    from sshc.cli.fault_tables import config_meta, fault_settings, format_fault_table
    from sshc.cli.output import OutputSet
    from sshc.cli.progress import progress_bar
    from sshc.plotting.faults import fault_figures
    from sshc.scenarios.fault_trials import FaultConfig, run_faults

    out: Path = args.out
    noise_sd = float(np.sqrt(0.3)) if args.noise_sd is None else args.noise_sd
    config = FaultConfig(seed=args.seed, trials=args.trials, noise_sd=noise_sd, **fault_settings(args))
    with OutputSet(out, "faults") as outputs:
        start = time.perf_counter()
        with progress_bar("faults", args.quiet) as progress:
            table, runs = run_faults(config, progress=progress)
        elapsed = time.perf_counter() - start
        written = []
        for family, fig in fault_figures(runs).items():
            outputs.save_figure(f"faults_{family}.png", fig)
            written.append(f"faults_{family}.png")
        outputs.write_json("faults.json", {"config": config_meta(config), "faults": table})
        outputs.commit()
    print(format_fault_table(table))
    print(f"wrote {out / 'faults.json'}, {', '.join(written)} in {out} ({elapsed:.1f} s)")
    return 0


def add_parser(subparsers: Any) -> None:
    """Register ``sshc faults [--hand H] [--synergy SPEC] [--file PATH] [--data DIR] [--out DIR]
    [--trials N] [--seed S] [--noise-sd X]``."""
    from sshc.cli.arguments import GLOSSARY_EPILOG, add_config_argument, positive_float, whole_number
    from sshc.cli.data import add_data_arguments
    from sshc.cli.progress import add_quiet_argument

    parser = subparsers.add_parser(
        "faults",
        help="fault-injection study of the fault-tolerant SSHC (about 75 s)",
        description="Run every fault scenario (dropouts, spikes, stuck sensor, bad and missing commands, "
        "a partly undefined G) against the clean run of the same seed, on the paper's hand or a "
        "20-joint hand; write DIR/faults.json and one figure per fault family. Takes about 75 s on "
        "the paper's hand with 3 trials (longer on a loaded machine), a few minutes on a 20-joint "
        "hand. The MPL hand uses the built-in space when no ROC file is found.",
        epilog=GLOSSARY_EPILOG,
    )
    parser.add_argument(
        "--out", type=Path, default=Path("sshc-out"), metavar="DIR", help="output folder (./sshc-out)"
    )
    parser.add_argument("--trials", type=whole_number(1), default=3, metavar="N", help="seeded trials (3)")
    parser.add_argument("--seed", type=whole_number(0), default=0, metavar="S", help="random seed (0)")
    parser.add_argument(
        "--noise-sd",
        type=positive_float,
        default=None,
        metavar="X",
        help="feedback noise standard deviation (paper: sqrt(0.3), the paper's; 20-joint hands: 0.05 rad)",
    )
    parser.add_argument(
        "--hand", choices=("paper", "mpl", "human20"), default="paper", help="the plant (paper)"
    )
    parser.add_argument(
        "--synergy",
        metavar="SPEC",
        help="20-joint hands: 'roc:NAME[,NAME...]' (mpl; 'roc:Power Grasp,Tip Grasp') or 'eigen:M' "
        "(human20; 'eigen:2')",
    )
    add_data_arguments(parser)
    add_quiet_argument(parser)
    add_config_argument(parser, "the default SSHC's fault handling settings")
    parser.set_defaults(func=_run)
