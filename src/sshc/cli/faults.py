"""``sshc faults``: the fault-injection study of the default SSHC, on any hand.

``--hand paper`` (the default) runs it on the paper's three-finger hand; ``--hand mpl`` (``--synergy
'roc:NAME[,NAME...]'``, default ``'roc:Power Grasp,Tip Grasp'``) and ``--hand human20``
(``--synergy eigen:M``, default ``eigen:2``) on a 20-joint hand, reading the synergy file from
``--file`` or ``--data`` as ``sshc evaluate`` does (the MPL hand falls back to the built-in space
when no data is found). Each hand is a task of :mod:`sshc.scenarios.fault_tasks`, run by the one
driver :func:`sshc.scenarios.fault_study.run_faults`. Takes about 75 s on the paper's hand with the
default 3 trials (longer on a loaded machine: 49 s measured for ``--trials 1``), a few minutes on a
20-joint hand.
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["TABLE_COUNTS", "TABLE_METRICS", "add_parser", "format_fault_table"]

_PROG = "sshc faults"


#: Metrics shown in the printed table (every metric is in faults.json).
TABLE_METRICS = (
    "pinch_index",
    "pinch_thumb",
    "full_middle",
    "full_index",
    "hold_mismatch",
    "stopped_mismatch",
    "free_mismatch",
    "contact_error",
    "free_closure",
    "full_middle_mismatch",
    "reopen_error",
    "drift_rms",
    "jitter_rms",
)
TABLE_COUNTS = (
    "compared",
    "nonfinite_outputs",
    "limit_violations",
    "motion_after_command_loss",
    "injected",
    "jumps_rejected",
    "joints_gated",
    "blocks_gated",
    "feedback_missing",
    "stuck_samples",
    "commands_rejected",
    "commands_missing",
    "watchdog_trips",
    "hold_steps",
    "output_faults",
    "model_faults",
    "updates_skipped",
    "crashed",
)


def _cell(value: Any) -> str:
    if value is None or (isinstance(value, float) and not np.isfinite(value)):
        return "-"
    return f"{value:.3f}" if abs(value) < 1e4 else f"{value:.3g}"


def format_fault_table(faults: Mapping[str, Mapping[str, Mapping[str, float]]]) -> str:
    """Per fault and controller: clean, faulty and change of each core metric, then the counts."""
    lines: list[str] = []
    for fault, per_controller in faults.items():
        lines.append(f"[{fault}]")
        for name, m in per_controller.items():
            lines.append(f"  {name}: {'metric':22s}{'clean':>10s}{'faulty':>10s}{'change':>10s}")
            for key in TABLE_METRICS:
                if key in m:
                    cells = (m.get(f"{key}_clean"), m.get(key), m.get(f"{key}_change"))
                    lines.append(
                        f"  {'':{len(name) + 2}s}{key:22s}" + "".join(f"{_cell(c):>10s}" for c in cells)
                    )
            counts = ", ".join(f"{k}={_cell(m[k])}" for k in TABLE_COUNTS if k in m)
            lines.append(f"  {'':{len(name) + 2}s}{counts}")
    return "\n".join(lines)


def _config_meta(config: Any, noise_sd: float) -> dict[str, Any]:
    """The study's seed, trials, noise and safety settings, for ``faults.json``."""
    from sshc.controllers.sshc import describe_features, feature_set

    settings = config.safe
    gating = settings.gating
    return {
        "seed": config.seed,
        "trials": config.trials,
        "noise_sd": noise_sd,
        "watchdog_s": settings.watchdog_s,
        "max_command": settings.max_command,
        "stuck_samples": settings.stuck_samples,
        "joint_threshold": None if gating is None else gating.joint_threshold,
        "nis_false_alarm": None if gating is None else gating.nis_false_alarm,
        "readmit_after": None if gating is None else gating.readmit_after,
        "features": {"sshc": describe_features(feature_set(faults=settings)), "filter_alone": {}},
    }


def _fault_settings(args: Any) -> dict[str, Any]:
    """The study's fault-handling settings from ``--config`` (a file that sets anything else is
    refused: the study would not apply it)."""
    if args.config is None:
        return {}
    if args.config.fault_handling is None:
        raise ValueError("--config: fault_handling.enabled is false, but the fault study needs it")
    args.config.check_applies("sshc faults", ("fault_handling",))
    return {"safe": args.config.fault_handling}


def _task(args: argparse.Namespace) -> tuple[Any, dict[str, Any]]:
    """The fault task of ``args.hand`` and what ``faults.json`` says of the hand."""
    from sshc.scenarios.fault_tasks import hand_fault_task, paper_fault_task

    if args.hand == "paper":
        if args.synergy is not None or args.file is not None:
            raise ValueError("--synergy and --file need --hand mpl or --hand human20")
        return paper_fault_task(), {}
    from sshc.cli.data import DEFAULT_SYNERGY, load_hand_task

    text = DEFAULT_SYNERGY[args.hand] if args.synergy is None else args.synergy
    task, source = load_hand_task(args, args.hand, text, _PROG)
    return hand_fault_task(task), {"hand": args.hand, "synergy": text, "file": source, "task": task.name}


def _run(args: argparse.Namespace) -> int:
    from sshc.cli.output import OutputSet
    from sshc.cli.progress import progress_bar
    from sshc.plotting.faults import fault_figures
    from sshc.scenarios.fault_study import FaultConfig, run_faults
    from sshc.scenarios.fault_tasks import HAND_SPIKE_RAD

    out: Path = args.out
    task, hand_meta = _task(args)
    config = FaultConfig(seed=args.seed, trials=args.trials, noise_sd=args.noise_sd, **_fault_settings(args))
    noise_sd, q_p_scale = config.resolved(task)
    with OutputSet(out, "faults") as outputs:
        start = time.perf_counter()
        with progress_bar("faults", args.quiet) as progress:
            table, runs = run_faults(task, config, progress=progress)
        elapsed = time.perf_counter() - start
        written = []
        for family, fig in fault_figures(runs, task).items():
            outputs.save_figure(f"faults_{family}.png", fig)
            written.append(f"faults_{family}.png")
        meta = _config_meta(config, noise_sd)
        if hand_meta:  # a 20-joint hand
            meta |= hand_meta | {
                "q_p_scale": q_p_scale,
                "hold_duration": config.hold_duration,
                "spike_rad": HAND_SPIKE_RAD,
            }
        outputs.write_json("faults.json", {"config": meta, "faults": table})
        outputs.commit()
    print(format_fault_table(table))
    print(f"wrote {out / 'faults.json'}, {', '.join(written)} in {out} ({elapsed:.1f} s)")
    return 0


def add_parser(subparsers: Any) -> None:
    """Register ``sshc faults [--hand H] [--synergy SPEC] [--file PATH] [--data DIR] [--out DIR]
    [--trials N] [--seed S] [--noise-sd X]``."""
    from sshc.cli.arguments import GLOSSARY_EPILOG, add_config_argument, add_study_arguments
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
    add_study_arguments(
        parser,
        out="sshc-out",
        trials=3,
        noise_sd=None,
        noise_help="feedback noise standard deviation (paper: sqrt(0.3), the paper's; "
        "20-joint hands: 0.05 rad)",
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
    add_config_argument(
        parser, "the default SSHC's fault handling settings; a file that sets anything else is refused"
    )
    parser.set_defaults(func=_run)
