"""``sshc bound roc|tails|frontier``: the SSHC measured against the best achievable, one command each.

- ``roc``: the push-detection bound, the Bayes detectors (told the push's direction; told only
  that one joint is pushed) and the SSHC's push test (its operating point and a threshold sweep);
  writes ``roc.json`` and ``roc.png``;
- ``tails``: per-trial release latencies (every hold time) and along retained fractions with
  their p95 / worst; writes ``tails.json`` and ``tails.png``;
- ``frontier``: drift against compliance for the default SSHC (the rest model, over its push
  test's threshold), the SSHC with the displacement test at rest, the paper's filter and inverse
  feedback over three seeds, with the Bayes
  detector's curve; writes ``frontier_bound.json`` and ``frontier_bound.png``.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path
from typing import Any

__all__ = ["add_parser", "format_bound", "format_roc", "format_tails"]

_FILES = {"roc": "roc", "tails": "tails", "frontier": "frontier_bound"}


def add_parser(subparsers: Any) -> None:
    """Register ``sshc bound {roc,tails,frontier} [--out DIR] [--seed S] [--trials N] [--noise-sd X]``."""
    import numpy as np

    from sshc.cli.arguments import GLOSSARY_EPILOG, positive_float, whole_number
    from sshc.cli.progress import add_quiet_argument

    parser = subparsers.add_parser(
        "bound",
        help="the SSHC against the best achievable: push ROC, per-trial tails, frontier (minutes)",
        description="Measure the default SSHC against a Bayes-optimal reference on the paper's hand. "
        "'roc': push detection against false alarms at rest, with the bound and the SSHC's threshold "
        "swept (about 3 min at 100 trials); 'tails': per-trial release latencies and along retained "
        "fractions with p95 and worst (about 1 min at 100 trials); 'frontier': drift against "
        "compliance over three seeds with the Bayes detector's curve (several minutes at 20 trials).",
        epilog=GLOSSARY_EPILOG,
    )
    parser.add_argument("action", choices=tuple(_FILES), help="what to measure")
    parser.add_argument(
        "--out", type=Path, default=Path("sshc-out"), metavar="DIR", help="output folder (./sshc-out)"
    )
    parser.add_argument("--seed", type=whole_number(0), default=0, metavar="S", help="random seed (0)")
    parser.add_argument(
        "--trials",
        type=whole_number(1),
        default=None,
        metavar="N",
        help="trials per point (roc, tails: 100; frontier: 20)",
    )
    parser.add_argument(
        "--noise-sd",
        type=positive_float,
        default=float(np.sqrt(0.3)),
        metavar="X",
        help="feedback noise standard deviation (sqrt(0.3), the paper's)",
    )
    parser.add_argument(
        "--controller",
        choices=("sshc", "sshc_push"),
        default="sshc",
        help="roc: the push test placed on the bound: the default SSHC's rest model (sshc) or the "
        "displacement test at rest in its place (sshc_push); tails: sshc_push adds its trials "
        "beside the default's",
    )
    parser.add_argument(
        "--rest-seconds",
        type=positive_float,
        default=60.0,
        metavar="S",
        help="roc: length of each rest its false alarms are counted over (60)",
    )
    add_quiet_argument(parser)
    parser.set_defaults(func=_run)


def _cell(value: Any, digits: int = 3) -> str:
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "never"
    return f"{value:.{digits}f}"


def format_tails(tails: dict[str, Any]) -> str:
    """Release tails per hold time and the along tails, one row each per controller."""
    lines = [f"  {'release':24s}{'T':>6s}{'mean':>8s}{'p50':>8s}{'p95':>8s}{'worst':>8s}{'never':>7s}"]
    for name, per_hold in tails["release"].items():
        for key, t in per_hold.items():
            lines.append(
                f"  {name:24s}{key[1:]:>6s}{_cell(t['mean']):>8s}{_cell(t['p50']):>8s}"
                f"{_cell(t['p95']):>8s}{_cell(t['worst']):>8s}{int(t['never']):>7d}"
            )
    lines.append(f"  {'along retained':24s}{'mean':>8s}{'sd':>8s}{'p50':>8s}{'p05':>8s}{'worst':>8s}")
    for name, t in tails["along"].items():
        lines.append(
            f"  {name:24s}{_cell(t['mean']):>8s}{_cell(t['sd']):>8s}{_cell(t['p50']):>8s}"
            f"{_cell(t['p05']):>8s}{_cell(t['worst']):>8s}"
        )
    return "\n".join(lines)


def format_roc(roc: dict[str, Any]) -> str:
    """The SSHC's points against the bound and the two Bayes detectors at the same false-alarm
    rate: told the push's direction (``Bayes``), told only that one joint is pushed (``bank``)."""
    head = (
        f"  {'point':18s}{'FA/min':>8s}{'P_D':>7s}{'bound':>7s}{'Bayes':>7s}{'bank':>7s}"
        f"{'retained':>9s}{'Bayes ret':>10s}{'ratio':>7s}{'bank ret':>9s}{'ratio':>7s}"
    )
    name = roc["sshc"].get("controller", "sshc")
    rows = [(f"{name} (default)", roc["sshc"])] + [
        (f"threshold {p['threshold']:g}", p) for p in roc["sshc_sweep"]
    ]
    lines = [head]
    for label, p in rows:
        lines.append(
            f"  {label:18s}{p['false_alarms_per_min']:>8.3f}{p['detection']:>7.3f}"
            f"{_cell(p['bound_detection']):>7s}"
            f"{_cell(p['bayes_detection']):>7s}{_cell(p.get('bank_detection')):>7s}"
            f"{p['retained_fraction']:>9.3f}"
            f"{_cell(p['bayes_retained_fraction']):>10s}{_cell(p['retained_ratio_to_bayes'], 2):>7s}"
            f"{_cell(p.get('bank_retained_fraction')):>9s}{_cell(p.get('retained_ratio_to_bank'), 2):>7s}"
        )
    return "\n".join(lines)


def format_bound(bound: dict[str, Any]) -> str:
    """One line: the SSHC's push test against the bound and the Bayes detectors (:func:`bound_summary`)."""
    p = bound["sshc"]
    if p.get("at_upper_rate"):  # no false alarm seen: the detectors read at the rate's upper bound
        rate = (
            f"no false alarm in {p['rest_minutes']:.2g} min of rest (under "
            f"{p['false_alarms_per_min_upper']:.2g}/min at 95 %; the others read there, at most)"
        )
        at_least = "at least "
    else:
        rate, at_least = f"{p['false_alarms_per_min']:.2f} false alarms/min", ""
    return (
        f"[bound] along push: SSHC {rate}, detects "
        f"{p['detection']:.2f} (bound {_cell(p['bound_detection'])}, Bayes detector "
        f"{_cell(p['bayes_detection'])}, bank {_cell(p.get('bank_detection'))}); retained "
        f"{p['retained_fraction']:.3f} against the Bayes detector's {_cell(p['bayes_retained_fraction'])} "
        f"(ratio {at_least}{_cell(p['retained_ratio_to_bayes'], 2)}) and the bank's "
        f"{_cell(p.get('bank_retained_fraction'))} "
        f"(ratio {at_least}{_cell(p.get('retained_ratio_to_bank'), 2)})"
    )


def _run(args: argparse.Namespace) -> int:
    from sshc.cli.output import OutputSet
    from sshc.cli.progress import progress_bar

    name = _FILES[args.action]
    with OutputSet(args.out, f"bound-{args.action}") as outputs:
        from sshc.plotting import bounds
        from sshc.scenarios import bound_study, tails
        from sshc.scenarios.reproduce import ReproduceConfig

        trials = args.trials if args.trials is not None else (20 if args.action == "frontier" else 100)
        config = ReproduceConfig(seed=args.seed, trials=trials, noise_sd=args.noise_sd)
        with progress_bar(args.action, args.quiet) as progress:
            if args.action == "roc":
                data = bound_study.run_roc(
                    config, controller=args.controller, rest_s=args.rest_seconds, progress=progress
                )
                fig = bounds.roc_figure(data)
                text = format_roc(data)
            elif args.action == "tails":
                names = ("sshc", "sshc_push") if args.controller == "sshc_push" else ("sshc",)
                data = tails.run_tails(config, names, progress=progress)
                fig = bounds.tails_figure(data)
                text = format_tails(data)
            else:
                data = bound_study.run_bound_frontier(config, progress=progress)
                fig = bounds.bound_frontier_figure(data)
                text = ""
        header = {"seed": args.seed, "trials": trials, "controller": args.controller}
        outputs.write_json(f"{name}.json", {"config": header, **data})
        outputs.save_figure(f"{name}.png", fig)
        outputs.commit()
    if text:
        print(text)
    print(f"wrote {args.out / (name + '.json')}, {args.out / (name + '.png')}")
    return 0
