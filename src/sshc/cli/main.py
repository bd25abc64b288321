"""``sshc`` command line: ``sshc reproduce`` runs the paper's experiment; other subcommands come
from the modules in ``_SUBCOMMAND_MODULES``."""

from __future__ import annotations

import argparse
import importlib
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from sshc.cli.arguments import positive_float, whole_number
from sshc.estimation.model import TRANSITIONS

__all__ = ["build_parser", "main"]

#: Modules that each add one subcommand: ``add_parser(subparsers)`` registers it and sets
#: ``func`` (a callable taking the parsed arguments and returning the exit status).
_SUBCOMMAND_MODULES: tuple[str, ...] = (
    "sshc.cli.bench",
    "sshc.cli.synergy",
    "sshc.cli.evaluate",
    "sshc.cli.faults",
    "sshc.cli.sim",
    "sshc.cli.run",
    "sshc.cli.vmpl_sim",
    "sshc.cli.replay",
)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="sshc", description="State-Space Hand Controller toolkit.")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    rep = sub.add_parser(
        "reproduce",
        help="run the paper's experiment (Fig. 5) with both baselines",
        description="Run every scenario of the paper's experiment for the SSHC, the integrator and "
        "inverse feedback; write DIR/fig5.png, DIR/frontier.png and DIR/metrics.json.",
    )
    rep.add_argument(
        "--out", type=Path, default=Path("sshc-out"), metavar="DIR", help="output folder (./sshc-out)"
    )
    rep.add_argument("--seed", type=whole_number(0), default=0, metavar="S", help="random seed (0)")
    rep.add_argument(
        "--trials", type=whole_number(1), default=5, metavar="N", help="seeded trials per scenario (5)"
    )
    rep.add_argument(
        "--noise-sd",
        type=positive_float,
        default=float(np.sqrt(0.3)),
        metavar="X",
        help="feedback noise standard deviation (sqrt(0.3) = 0.548: the paper's N(0, 0.3) as a variance)",
    )
    rep.add_argument("--transition", choices=TRANSITIONS, default="shift", help="velocity-slot model (shift)")
    rep.set_defaults(func=_reproduce)
    for module in _SUBCOMMAND_MODULES:
        importlib.import_module(module).add_parser(sub)
    return parser


def _reproduce(args: argparse.Namespace) -> int:
    # Imported here so that `sshc --help` stays fast.
    from sshc.cli.output import format_metrics_table, save_figure_atomic, write_json_atomic
    from sshc.plotting.figures import fig5_figure, frontier_figure
    from sshc.scenarios.reproduce import ReproduceConfig, fig5_trajectories, run_frontier, run_scenarios

    out: Path = args.out
    if out.exists() and not out.is_dir():
        print(f"sshc reproduce: --out {out} exists and is not a folder", file=sys.stderr)
        return 2
    config = ReproduceConfig(
        seed=args.seed, trials=args.trials, noise_sd=args.noise_sd, transition=args.transition
    )
    start = time.perf_counter()
    scenarios = run_scenarios(config)
    frontier = run_frontier(config)
    trajectories = fig5_trajectories(config)
    elapsed = time.perf_counter() - start
    metrics = {"config": config.as_dict(), "scenarios": {**scenarios, "frontier": frontier}}
    save_figure_atomic(out / "fig5.png", fig5_figure(trajectories, config.noise_sd))
    save_figure_atomic(out / "frontier.png", frontier_figure(frontier, config.noise_sd))
    write_json_atomic(out / "metrics.json", metrics)
    print(format_metrics_table(scenarios))
    comparison: dict[str, Any] = dict(frontier["comparison"])
    ratios = ", ".join(f"{r:.2f}" for r in comparison["drift_ratio_at_equal_retained"])
    print(f"[frontier] SSHC/inverse-feedback drift at equal retained fraction: {ratios or 'no overlap'}")
    print(
        f"[frontier] SSHC dominates: {comparison['sshc_dominates']}"
        f" (beats every point of inverse feedback's front: {comparison['sshc_beats_every_point']})"
    )
    ratios = ", ".join(f"{r:.2f}" for r in comparison["adaptive_drift_ratio_at_equal_retained"])
    print(f"[frontier] adaptive SSHC/inverse-feedback drift at equal retained: {ratios or 'no overlap'}")
    print(
        f"[frontier] adaptive SSHC dominates: {comparison['sshc_adaptive_dominates']}"
        f" (beats every point: {comparison['sshc_adaptive_beats_every_point']})"
    )
    print(f"wrote {out / 'fig5.png'}, {out / 'frontier.png'}, {out / 'metrics.json'} ({elapsed:.1f} s)")
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``sshc`` command; returns the exit status."""
    args = build_parser().parse_args(argv)
    return int(args.func(args))


if __name__ == "__main__":
    raise SystemExit(main())
