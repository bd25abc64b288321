"""``sshc`` command line: ``sshc reproduce`` runs the paper's experiment; other subcommands come
from the modules in ``_SUBCOMMAND_MODULES``.

:func:`main` is the one place where failures become the command line's promise: a bad argument,
an unreadable input or an unwritable output is one line on stderr and exit status 2; a closed
output pipe (``sshc ... | head``) ends quietly; Ctrl-C is one line and exit status 130. Set
``SSHC_DEBUG=1`` to see the traceback instead.
"""

from __future__ import annotations

import argparse
import importlib
import importlib.metadata
import os
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from sshc.cli.arguments import GLOSSARY_EPILOG, add_config_argument, add_study_arguments
from sshc.cli.progress import add_quiet_argument, progress_bar
from sshc.estimation.model import TRANSITIONS, Transition

__all__ = ["EXIT_BROKEN_PIPE", "EXIT_INTERRUPTED", "EXIT_USAGE", "build_parser", "main"]

EXIT_USAGE = 2
EXIT_INTERRUPTED = 130
#: 128 + SIGPIPE, what a shell reports for a command stopped by a closed pipe.
EXIT_BROKEN_PIPE = 141

#: Modules that each add one subcommand: ``add_parser(subparsers)`` registers it and sets
#: ``func`` (a callable taking the parsed arguments and returning the exit status).
_SUBCOMMAND_MODULES: tuple[str, ...] = (
    "sshc.cli.config",
    "sshc.cli.synergy",
    "sshc.cli.evaluate",
    "sshc.cli.long_sessions",
    "sshc.cli.faults",
    "sshc.cli.sim",
    "sshc.cli.run",
    "sshc.cli.vmpl_sim",
    "sshc.cli.replay",
    "sshc.cli.bound",
    "sshc.cli.sweep",
    "sshc.cli.tune",
    "sshc.cli.diagnose",
    "sshc.cli.fit_noise",
)


def build_parser() -> argparse.ArgumentParser:
    from sshc import __version__

    parser = argparse.ArgumentParser(
        prog="sshc", description="State-Space Hand Controller toolkit.", epilog=GLOSSARY_EPILOG
    )
    parser.add_argument("--version", action="version", version=f"sshc {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    rep = sub.add_parser(
        "reproduce",
        help="run the paper's experiment (Fig. 5) with both baselines (about 20 s)",
        description="Run every scenario of the paper's experiment for the SSHC, the integrator and "
        "inverse feedback; write DIR/fig5.png, DIR/frontier.png and DIR/metrics.json. Takes about "
        "20 s on a 2-core machine (16-21 s measured; the trials run batched, so --trials 1 is "
        "hardly faster).",
        epilog=GLOSSARY_EPILOG,
    )
    add_study_arguments(
        rep,
        out="sshc-out",
        trials=5,
        noise_sd=float(np.sqrt(0.3)),
        noise_help="feedback noise standard deviation (sqrt(0.3) = 0.548: the paper's N(0, 0.3) "
        "as a variance)",
    )
    rep.add_argument(
        "--transition",
        choices=TRANSITIONS,
        default=None,
        help="velocity-slot model (shift, or the --config file's)",
    )
    add_config_argument(
        rep,
        "the SSHCs' tuning (q_p_scale, q_v, r_c, transition) and features (fault_handling, "
        "stall_restart, push_restart, rest_hold); a file that sets anything else is refused",
    )
    add_quiet_argument(rep)
    rep.set_defaults(func=_reproduce)
    for module in _SUBCOMMAND_MODULES:
        importlib.import_module(module).add_parser(sub)
    # Commands of installed add-on packages (the benchmarks register `sshc bench` this way):
    # entry points of the group "sshc.commands", each an ``add_parser(subparsers)`` function.
    for entry in importlib.metadata.entry_points(group="sshc.commands"):
        entry.load()(sub)
    return parser


def _reproduce(args: argparse.Namespace) -> int:
    # Imported here so that `sshc --help` stays fast.
    from sshc.cli.output import OutputSet
    from sshc.cli.tables import format_metrics_table

    out: Path = args.out
    settings: dict[str, Any] = {}
    transition: Transition = "shift"
    if args.config is not None:  # checked before anything is written
        args.config.check_delays(1, 3, "the paper's hand")
        settings = args.config.study_settings()
        args.config.check_applies("sshc reproduce", args.config.STUDY_APPLIES)
        transition = args.config.filter.transition  # checked when the file was read
    with OutputSet(out, "reproduce") as outputs:  # checked before the (slower) imports and the work
        from sshc.plotting.figures import fig5_figure, frontier_figure
        from sshc.scenarios.reproduce import ReproduceConfig, fig5_trajectories, run_frontier, run_scenarios

        config = ReproduceConfig(
            seed=args.seed,
            trials=args.trials,
            noise_sd=args.noise_sd,
            transition=transition if args.transition is None else args.transition,
            **settings,
        )
        start = time.perf_counter()
        with progress_bar("scenarios", args.quiet) as progress:
            scenarios = run_scenarios(config, progress=progress)
        with progress_bar("frontier", args.quiet) as progress:
            frontier = run_frontier(config, progress=progress)
        trajectories = fig5_trajectories(config)
        from sshc.scenarios.bound_study import bound_summary
        from sshc.scenarios.tails import run_tails

        tails: dict[str, object] = dict(run_tails(config))
        bound: dict[str, object] = bound_summary(config)
        elapsed = time.perf_counter() - start
        metrics = {"config": config.as_dict(), "scenarios": {**scenarios, "frontier": frontier}}
        metrics |= {"tails": tails, "bound": bound}
        outputs.save_figure("fig5.png", fig5_figure(trajectories, config.noise_sd))
        outputs.save_figure("frontier.png", frontier_figure(frontier, config.noise_sd))
        outputs.write_json("metrics.json", metrics)
        outputs.commit()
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
    from sshc.cli.bound import format_bound, format_tails

    print(f"[tails] per trial ({config.trials} trials)\n{format_tails(tails)}")
    print(format_bound(bound))
    print(f"wrote {out / 'fig5.png'}, {out / 'frontier.png'}, {out / 'metrics.json'} ({elapsed:.1f} s)")
    return 0


def _command_name(args: argparse.Namespace | None) -> str:
    if args is None:
        return "sshc"
    parts = ["sshc", getattr(args, "command", None), getattr(args, "action", None)]
    return " ".join(p for p in parts if p)


def _one_line(exc: BaseException) -> str:
    if isinstance(exc, OSError) and exc.strerror:
        where = f"{exc.filename}: " if exc.filename is not None else ""
        return f"{where}{exc.strerror}"
    return " ".join(str(exc).split()) or type(exc).__name__


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``sshc`` command; returns the exit status.

    Exit status 0 on success, 2 for a bad argument or file (one line on stderr), 130 after Ctrl-C,
    141 when the reader of the output went away (``| head``).
    """
    from sshc.cli.output import record_command

    args: argparse.Namespace | None = None
    record_command(list(sys.argv[1:] if argv is None else argv))
    try:
        args = build_parser().parse_args(argv)
        status = int(args.func(args))
        sys.stdout.flush()
        return status
    except KeyboardInterrupt:
        print(f"{_command_name(args)}: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    except BrokenPipeError:
        # The reader closed the pipe: send what is still buffered nowhere (so that the flush at
        # exit does not fail again), and stop quietly.
        if sys.stdout is sys.__stdout__ and sys.stdout is not None:
            try:
                devnull = os.open(os.devnull, os.O_WRONLY)
                os.dup2(devnull, sys.stdout.fileno())
            except (OSError, ValueError):
                pass
        return EXIT_BROKEN_PIPE
    except (OSError, ValueError, MemoryError) as exc:
        if os.environ.get("SSHC_DEBUG"):
            raise
        print(f"{_command_name(args)}: {_one_line(exc)}", file=sys.stderr)
        return EXIT_USAGE


if __name__ == "__main__":
    raise SystemExit(main())
