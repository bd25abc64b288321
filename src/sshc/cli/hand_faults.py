"""``sshc faults --hand mpl|human20``: the fault-injection study on a 20-joint hand."""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from sshc.cli.progress import progress_bar

__all__ = ["DEFAULT_SYNERGY", "run_hand"]

_PROG = "sshc faults"
#: Synergy space per hand when ``--synergy`` is not given.
DEFAULT_SYNERGY = {"mpl": "roc:Power Grasp,Tip Grasp", "human20": "eigen:2"}


def run_hand(args: argparse.Namespace) -> int:
    """Run the study on ``args.hand`` in ``args.synergy`` and write ``faults.json`` and figures."""
    from sshc.cli.data import load_hand_task
    from sshc.cli.fault_tables import config_meta, fault_settings, format_fault_table
    from sshc.cli.output import OutputSet
    from sshc.plants.hands import DEFAULT_NOISE_SD
    from sshc.plotting.hand_faults import hand_fault_figures
    from sshc.scenarios.hand_faults import HAND_SPIKE_RAD, HandFaultConfig, run_hand_faults

    out: Path = args.out
    text = DEFAULT_SYNERGY[args.hand] if args.synergy is None else args.synergy
    task, source = load_hand_task(args, args.hand, text, _PROG)
    noise_sd = DEFAULT_NOISE_SD if args.noise_sd is None else args.noise_sd
    config = HandFaultConfig(seed=args.seed, trials=args.trials, noise_sd=noise_sd, **fault_settings(args))
    with OutputSet(out, "faults") as outputs:
        start = time.perf_counter()
        with progress_bar("faults", args.quiet) as progress:
            table, runs = run_hand_faults(task, config, progress=progress)
        elapsed = time.perf_counter() - start
        written = []
        for family, fig in hand_fault_figures(runs, task).items():
            outputs.save_figure(f"faults_{family}.png", fig)
            written.append(f"faults_{family}.png")
        meta = config_meta(config) | {
            "hand": args.hand,
            "synergy": text,
            "file": source,
            "task": task.name,
            "q_p_scale": config.q_p_scale,
            "hold_duration": config.hold_duration,
            "spike_rad": HAND_SPIKE_RAD,
        }
        outputs.write_json("faults.json", {"config": meta, "faults": table})
        outputs.commit()
    print(format_fault_table(table))
    print(f"wrote {out / 'faults.json'}, {', '.join(written)} in {out} ({elapsed:.1f} s)")
    return 0
