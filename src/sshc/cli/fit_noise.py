"""``sshc fit-noise RECORDING``: fit Q_p, Q_v, R_f and R_c to a recorded session.

Maximises the innovation likelihood of the filter alone (:func:`sshc.diagnostics.fit_noise`),
prints the estimates with their standard errors and writes a controller configuration with them.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from sshc.cli.diagnose import add_model_arguments, session_model

__all__ = ["add_parser"]


def _run(args: argparse.Namespace) -> int:
    import dataclasses

    import numpy as np

    from sshc.config import ControllerConfig, read_controller_config, write_controller_config
    from sshc.diagnostics import NOISE_NAMES, fit_noise

    if args.write is not None and args.write.exists() and not args.force:
        print(f"sshc fit-noise: {args.write} exists (--force to replace it)", file=sys.stderr)
        return 2
    if args.write is not None and not args.write.parent.is_dir():
        print(f"sshc fit-noise: {args.write.parent} is not a folder", file=sys.stderr)
        return 2
    try:
        session, params = session_model(args)
        template = dataclasses.replace(params, constrain_to_box=False, clip_output=False)
        from sshc.cli.diagnose import _first_position

        start = params.synergy.control_box.clip(_first_position(params, session.feedback))
        (fit,) = fit_noise(
            session.feedback, session.commands, template, initial_position=start, max_iter=args.max_iter
        )
    except (ValueError, OSError) as exc:
        print(f"sshc fit-noise: {exc}", file=sys.stderr)
        return 2
    except np.linalg.LinAlgError:
        print(
            f"sshc fit-noise: {args.recording}: the session does not determine every noise term",
            file=sys.stderr,
        )
        return 2
    state = "converged" if fit.converged else f"NOT converged after {fit.iterations} iterations"
    steps = session.feedback.shape[0]
    print(f"{args.recording}: {steps} steps; {state}; log-likelihood {fit.log_likelihood:.2f}")
    print("| noise | estimate | standard error | start |")
    print("| --- | --- | --- | --- |")
    for name in NOISE_NAMES:
        start_value = float(np.mean(np.diag(getattr(template, name))))
        print(f"| {name} | {fit.variance[name]:.4g} | {fit.variance_se[name]:.2g} | {start_value:.4g} |")
    if args.write is not None:
        config = read_controller_config(args.config) if args.config is not None else ControllerConfig()
        r_f = fit.variance["r_f"]
        # default_params scales Q_p with the feedback variance: q_p_scale relative to the fitted R_f.
        q_p_scale = config.filter.q_p_scale * float(np.exp(fit.log_scale[0] - fit.log_scale[2]))
        filt = dataclasses.replace(
            config.filter, q_p_scale=q_p_scale, q_v=fit.variance["q_v"], r_c=fit.variance["r_c"]
        )
        try:
            write_controller_config(dataclasses.replace(config, filter=filt), args.write)
        except OSError as exc:
            print(f"sshc fit-noise: {args.write}: cannot write ({exc.strerror})", file=sys.stderr)
            return 2
        print(f"wrote {args.write} (use it with feedback variance {r_f:.4g})")
    return 0


def add_parser(subparsers: Any) -> None:
    """Register ``sshc fit-noise RECORDING``."""
    parser = subparsers.add_parser(
        "fit-noise",
        help="fit Q_p, Q_v, R_f, R_c to a recorded session (maximum likelihood, with standard errors)",
        description="Fit the SSHC's noise to a recording (or an .npz with feedback (T, N) and commands "
        "(T, M)) by maximising the filter's innovation likelihood; print the estimates with standard "
        "errors and write a controller configuration with them. About a minute per 2 minutes of data.",
    )
    add_model_arguments(parser)
    parser.add_argument("--write", type=Path, metavar="TOML", help="write the fitted configuration here")
    parser.add_argument("--force", action="store_true", help="replace an existing TOML")
    parser.add_argument("--max-iter", type=int, default=30, help="Newton iterations at most (default 30)")
    parser.set_defaults(func=_run)
