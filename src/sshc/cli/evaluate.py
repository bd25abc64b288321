"""``sshc evaluate``: the 20-joint scenarios for the SSHC and both baselines on a synergy space.

With no arguments: the MPL hand in ``roc:Power Grasp,Tip Grasp``, read from
``DATA/mpl_gen3_roc.xml`` (MiniVIE's ROC tables; ``DATA`` is ``--data``, else ``$SSHC_DATA``, else
``../shared/data``) or, when that file is not there, from the project's built-in MPL space
(``--file builtin``, see sshc.synergy.builtin). ``--hand human20 --synergy eigen:M`` reads
GraspIt!'s eigengrasps (``DATA/graspit_human_eigen_cgdb.xml``); ``--file`` names the file.
Writes ``DIR/metrics.json`` (``{"provenance": ..., "config": ..., "scenarios": {SCENARIO:
{CONTROLLER: {METRIC: value}}}}``) and ``DIR/grasp.png``. Takes minutes: over 7 min with the
default 5 trials on a loaded 2-core machine, about 30 s with ``--trials 1``.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path
from typing import Any

from sshc.cli.arguments import GLOSSARY_EPILOG, add_config_argument, add_study_arguments
from sshc.cli.data import DEFAULT_FILES, DEFAULT_SYNERGY, add_data_arguments, load_hand_task
from sshc.cli.progress import add_quiet_argument, progress_bar

__all__ = ["DEFAULT_FILES", "add_parser"]

_PROG = "sshc evaluate"


def _run(args: argparse.Namespace) -> int:
    from sshc.cli.output import OutputSet
    from sshc.cli.tables import format_metrics_table
    from sshc.plotting.hands import grasp_figure
    from sshc.scenarios.evaluate import EvaluateConfig, grasp_trajectories, run_evaluation

    out: Path = args.out
    text = DEFAULT_SYNERGY[args.hand] if args.synergy is None else args.synergy
    task, source = load_hand_task(args, args.hand, text, _PROG, args.interpolation)
    settings: dict[str, Any] = {}
    if args.config is not None:
        args.config.check_delays(1, 3, "the 20-joint hands")
        settings = args.config.study_settings()
        applies = tuple(name for name in args.config.STUDY_APPLIES if name != "filter.transition")
        args.config.check_applies("sshc evaluate", applies)
    config = EvaluateConfig(seed=args.seed, trials=args.trials, noise_sd=args.noise_sd, **settings)
    with OutputSet(out, "evaluate") as outputs:
        start = time.perf_counter()
        with progress_bar("evaluate", args.quiet) as progress:
            scenarios = run_evaluation(task, config, progress=progress)
        trajectories = grasp_trajectories(task, config)
        elapsed = time.perf_counter() - start
        header: dict[str, Any] = {
            "hand": args.hand,
            "synergy": text,
            "file": source,
            "interpolation": args.interpolation,
            "task": task.name,
            "n_joints": task.synergy.n_joints,
            "n_controls": task.synergy.n_controls,
            "stopped_joints": [task.synergy.joint_names[j] for j in task.stopped_joints],
            "open_position": task.open_position.tolist(),
            "closed_position": task.closed_position.tolist(),
            "hold_position": task.hold_position.tolist(),
        }
        outputs.save_figure("grasp.png", grasp_figure(trajectories, task, config.noise_sd))
        outputs.write_json("metrics.json", {"config": header | config.as_dict(), "scenarios": scenarios})
        outputs.commit()
    print(format_metrics_table(scenarios))
    print(f"wrote {out / 'grasp.png'}, {out / 'metrics.json'} ({elapsed:.1f} s)")
    return 0


def add_parser(subparsers: Any) -> None:
    """Register ``sshc evaluate``."""
    parser = subparsers.add_parser(
        "evaluate",
        help="run the 20-joint scenarios on an MPL ROC space or human-hand eigengrasps (minutes)",
        description=__doc__,
        epilog=GLOSSARY_EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--hand", choices=tuple(DEFAULT_FILES), default="mpl", help="(mpl)")
    parser.add_argument(
        "--synergy",
        metavar="SPEC",
        help="'roc:NAME[,NAME...]' (mpl; 'roc:Power Grasp,Tip Grasp') or 'eigen:M' (human20; 'eigen:2')",
    )
    add_data_arguments(parser)
    parser.add_argument("--interpolation", choices=("linear", "pchip"), default="linear", help="ROC (linear)")
    add_study_arguments(
        parser,
        out="sshc-evaluate",
        trials=5,
        noise_sd=0.05,
        noise_help="feedback noise (0.05)",
        noise_metavar="RAD",
    )
    add_quiet_argument(parser)
    add_config_argument(
        parser,
        "the SSHCs' tuning (q_p_scale, q_v, r_c) and features (fault_handling, stall_restart, "
        "push_restart, rest_hold); a file that sets anything else is refused",
    )
    parser.set_defaults(func=_run)
