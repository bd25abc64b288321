"""``sshc evaluate``: the 20-joint scenarios for the SSHC and both baselines on a real synergy space.

``--hand mpl --synergy 'roc:Power Grasp,Tip Grasp'`` reads ROC tables (default
``DATA/mpl_gen3_roc.xml``); ``--hand human20 --synergy eigen:M`` reads eigengrasps (default
``DATA/graspit_human_eigen_cgdb.xml``); ``--file`` overrides the file and ``--data`` the folder
(``../shared/data``). Writes ``DIR/metrics.json`` (``{"config": ..., "scenarios": {SCENARIO:
{CONTROLLER: {METRIC: value}}}}``) and ``DIR/grasp.png``.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import Any

from sshc.cli.arguments import positive_float, whole_number

__all__ = ["DEFAULT_FILES", "add_parser"]

_PROG = "sshc evaluate"
#: Default synergy file per hand, inside the data folder.
DEFAULT_FILES = {"mpl": "mpl_gen3_roc.xml", "human20": "graspit_human_eigen_cgdb.xml"}
_KIND_FOR_HAND = {"mpl": "roc", "human20": "eigen"}


def _run(args: argparse.Namespace) -> int:
    from sshc.cli.output import format_metrics_table, save_figure_atomic, write_json_atomic
    from sshc.plotting.hands import grasp_figure
    from sshc.scenarios.evaluate import EvaluateConfig, grasp_trajectories, run_evaluation
    from sshc.scenarios.tasks import load_task, parse_synergy_spec

    out: Path = args.out
    try:
        spec = parse_synergy_spec(args.synergy)
        if spec.kind != _KIND_FOR_HAND[args.hand]:
            raise ValueError(
                f"--synergy {args.synergy!r}: the {args.hand} hand takes '{_KIND_FOR_HAND[args.hand]}:' specs"
            )
        if out.exists() and not out.is_dir():
            raise ValueError(f"--out {out} exists and is not a folder")
        path = args.file if args.file is not None else args.data / DEFAULT_FILES[args.hand]
        task = load_task(path, spec, args.interpolation)
    except ValueError as exc:
        print(f"{_PROG}: {exc}", file=sys.stderr)
        return 2
    config = EvaluateConfig(seed=args.seed, trials=args.trials, noise_sd=args.noise_sd)
    start = time.perf_counter()
    scenarios = run_evaluation(task, config)
    trajectories = grasp_trajectories(task, config)
    elapsed = time.perf_counter() - start
    header: dict[str, Any] = {
        "hand": args.hand,
        "synergy": args.synergy,
        "file": str(path),
        "interpolation": args.interpolation,
        "task": task.name,
        "n_joints": task.synergy.n_joints,
        "n_controls": task.synergy.n_controls,
        "stopped_joints": [task.synergy.joint_names[j] for j in task.stopped_joints],
        "open_position": task.open_position.tolist(),
        "closed_position": task.closed_position.tolist(),
        "hold_position": task.hold_position.tolist(),
    }
    save_figure_atomic(out / "grasp.png", grasp_figure(trajectories, task, config.noise_sd))
    write_json_atomic(out / "metrics.json", {"config": header | config.as_dict(), "scenarios": scenarios})
    print(format_metrics_table(scenarios))
    print(f"wrote {out / 'grasp.png'}, {out / 'metrics.json'} ({elapsed:.1f} s)")
    return 0


def add_parser(subparsers: Any) -> None:
    """Register ``sshc evaluate``."""
    parser = subparsers.add_parser(
        "evaluate",
        help="run the 20-joint scenarios on an MPL ROC space or human-hand eigengrasps",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--hand", choices=tuple(DEFAULT_FILES), required=True)
    parser.add_argument(
        "--synergy", required=True, metavar="SPEC", help="'roc:NAME[,NAME...]' (mpl) or 'eigen:M' (human20)"
    )
    parser.add_argument("--file", type=Path, metavar="PATH", help="synergy file (default: from --data)")
    parser.add_argument(
        "--data",
        type=Path,
        default=Path("../shared/data"),
        metavar="DIR",
        help="data folder (../shared/data)",
    )
    parser.add_argument("--interpolation", choices=("linear", "pchip"), default="linear", help="ROC (linear)")
    parser.add_argument(
        "--out", type=Path, default=Path("sshc-evaluate"), metavar="DIR", help="(./sshc-evaluate)"
    )
    parser.add_argument("--trials", type=whole_number(1), default=5, metavar="N", help="(5)")
    parser.add_argument("--seed", type=whole_number(0), default=0, metavar="S", help="(0)")
    parser.add_argument(
        "--noise-sd", type=positive_float, default=0.05, metavar="RAD", help="feedback noise (0.05)"
    )
    parser.set_defaults(func=_run)
