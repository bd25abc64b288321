"""``sshc faults --hand mpl|human20``: the fault-injection study on a 20-joint hand."""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

__all__ = ["DEFAULT_SYNERGY", "run_hand"]

_PROG = "sshc faults"
#: Synergy space per hand when ``--synergy`` is not given.
DEFAULT_SYNERGY = {"mpl": "roc:Power Grasp,Tip Grasp", "human20": "eigen:2"}


def run_hand(args: argparse.Namespace) -> int:
    """Run the study on ``args.hand`` in ``args.synergy`` and write ``faults.json`` and figures."""
    from sshc.cli.evaluate import DEFAULT_FILES
    from sshc.cli.fault_tables import config_meta, format_fault_table
    from sshc.cli.output import save_figure_atomic, write_json_atomic
    from sshc.plants.hands import DEFAULT_NOISE_SD
    from sshc.plotting.hand_faults import hand_fault_figures
    from sshc.scenarios.hand_faults import HAND_SPIKE_RAD, HandFaultConfig, run_hand_faults
    from sshc.scenarios.tasks import HAND_FOR_KIND, load_task, parse_synergy_spec

    out: Path = args.out
    text = DEFAULT_SYNERGY[args.hand] if args.synergy is None else args.synergy
    try:
        spec = parse_synergy_spec(text)
        if HAND_FOR_KIND[spec.kind] != args.hand:
            kind = "roc" if args.hand == "mpl" else "eigen"
            raise ValueError(f"--synergy {text!r}: the {args.hand} hand takes '{kind}:' specs")
        if out.exists() and not out.is_dir():
            raise ValueError(f"--out {out} exists and is not a folder")
        path = args.file if args.file is not None else args.data / DEFAULT_FILES[args.hand]
        task = load_task(path, spec)
    except ValueError as exc:
        print(f"{_PROG}: {exc}", file=sys.stderr)
        return 2
    noise_sd = DEFAULT_NOISE_SD if args.noise_sd is None else args.noise_sd
    config = HandFaultConfig(seed=args.seed, trials=args.trials, noise_sd=noise_sd)
    start = time.perf_counter()
    table, runs = run_hand_faults(task, config)
    elapsed = time.perf_counter() - start
    written = []
    for family, fig in hand_fault_figures(runs, task).items():
        figure = out / f"faults_{family}.png"
        save_figure_atomic(figure, fig)
        written.append(figure.name)
    meta = config_meta(config) | {
        "hand": args.hand,
        "synergy": text,
        "file": str(path),
        "task": task.name,
        "q_p_scale": config.q_p_scale,
        "hold_duration": config.hold_duration,
        "spike_rad": HAND_SPIKE_RAD,
    }
    write_json_atomic(out / "faults.json", {"config": meta, "faults": table})
    print(format_fault_table(table))
    print(f"wrote {out / 'faults.json'}, {', '.join(written)} in {out} ({elapsed:.1f} s)")
    return 0
