"""The fault study in small: the default SSHC (fault handling and both restarts) against the filter
alone on the paper's hand
under a few sensor, command and map faults, with one figure per fault family.

Run::

    python examples/fault_study.py --trials 1 --out out/faults
    python examples/fault_study.py --faults all --trials 3     # the whole study (about a minute)

Writes ``OUT/faults.json`` (per fault and controller: crashes, the grasp metrics with and without
the fault) and ``OUT/faults_FAMILY.png``.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

from sshc.plotting.faults import fault_figures
from sshc.scenarios.fault_study import FaultConfig, run_faults
from sshc.scenarios.fault_tasks import paper_fault_task
from sshc.scenarios.faults import FAULTS

#: A quick selection: one timed sensor fault, one command fault, the map fault.
QUICK = ("blackout_200ms", "command_stop_1s", "g_nan_region")


def build_config(trials: int, seed: int, faults: tuple[str, ...]) -> FaultConfig:
    """The one place the study's controllers are chosen: the default SSHC and the filter alone, with
    the study's own settings (stuck-sensor detection on), at the paper's feedback noise (variance 0.3)."""
    return FaultConfig(seed=seed, trials=trials, noise_sd=math.sqrt(0.3), faults=faults)


def main(argv: list[str] | None = None) -> int:
    names = [f.name for f in FAULTS]
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--trials", type=int, default=1, help="noise seeds per fault (1)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--faults", default=",".join(QUICK), help=f"comma list of {names}, or all")
    parser.add_argument("--out", type=Path, default=Path("out/fault_study"))
    args = parser.parse_args(argv)
    chosen = tuple(names) if args.faults == "all" else tuple(f.strip() for f in args.faults.split(","))
    unknown = sorted(set(chosen) - set(names))
    if unknown:
        parser.error(f"--faults: unknown {unknown}")

    table, runs = run_faults(paper_fault_task(), build_config(args.trials, args.seed, chosen))
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "faults.json").write_text(json.dumps(table, indent=2) + "\n")
    for family, fig in fault_figures(runs).items():
        fig.savefig(args.out / f"faults_{family}.png", dpi=150)
    for fault, by_controller in table.items():
        crashed = {c: row["crashed"] for c, row in by_controller.items()}
        print(f"{fault}: crashed {crashed}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
