"""``sshc diagnose RECORDING``: consistency of the SSHC filter's innovations on a recorded session.

Runs the filter alone (the configuration's tuning, features off) over the session's feedback and
commands, prints the NIS of the feedback and command blocks against their windowed chi-square
bounds and the whiteness of the feedback innovations, and writes a figure. A runtime recording
that carries the controller's own NIS (recorded live, features on) has it checked the same way
beside the filter's re-run, with the windows the runtime flagged as it ran.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

__all__ = ["START_VARIANCE", "add_model_arguments", "add_parser", "session_model"]

HAND_FEEDBACK_VARIANCE = {"paper": 0.3, "mpl": 0.05**2}
#: The initial covariance's diagonal of a filter run over a recording: its start is known only
#: from the first feedback, so it is wide (a tight one makes the first steps look like a model
#: error, and a noise fit explain them with more ``Q_p``).
START_VARIANCE = 1.0


def add_model_arguments(parser: argparse.ArgumentParser) -> None:
    """``RECORDING``, ``--hand``, ``--config``, ``--feedback-variance``: the session and its model."""
    parser.add_argument("recording", type=Path, metavar="RECORDING", help="a recording (CSV) or an .npz")
    parser.add_argument(
        "--hand",
        choices=sorted(HAND_FEEDBACK_VARIANCE),
        default=None,
        help="the hand's map (default: a runtime recording's own map and tuning, else paper)",
    )
    parser.add_argument("--config", type=Path, metavar="FILE", help="controller configuration (TOML)")
    parser.add_argument(
        "--feedback-variance",
        type=float,
        default=None,
        metavar="V",
        help="R_f variance (default: the hand's)",
    )


def session_model(args: argparse.Namespace) -> tuple[Any, Any]:
    """The session and the model of ``args``; a ``ValueError`` names what does not fit."""
    from sshc.config import ControllerConfig, read_controller_config
    from sshc.diagnostics.sessions import read_session

    session = read_session(args.recording)
    if args.hand is None and session.metadata is not None and "config" in session.metadata:
        return session, _recorded_model(args, session)
    hand = "paper" if args.hand is None else args.hand
    config = read_controller_config(args.config) if args.config is not None else ControllerConfig()
    g: Any
    if hand == "paper":
        from sshc.synergy.linear import paper_synergy

        g = paper_synergy()
    else:
        from sshc.scenarios.tasks import mpl_task
        from sshc.synergy.builtin import builtin_roc_tables

        g = mpl_task(builtin_roc_tables(), ["Power Grasp", "Tip Grasp"]).synergy
    variance = HAND_FEEDBACK_VARIANCE[hand] if args.feedback_variance is None else args.feedback_variance
    dt = session.dt if session.dt is not None and session.dt > 0 else 0.02
    params = config.params(g, feedback_variance=variance, dt=round(dt, 6))
    n, m = session.feedback.shape[1], session.commands.shape[1]
    if (n, m) != (params.n_joints, params.n_controls):
        raise ValueError(
            f"{args.recording}: {n} joints and {m} controls, the {hand} hand has "
            f"{params.n_joints} and {params.n_controls} (--hand?)"
        )
    return session, params


def _recorded_model(args: argparse.Namespace, session: Any) -> Any:
    """The model of the controller a runtime recording ran: its map, ``R_f`` and tuning file.

    ``--config`` and ``--feedback-variance`` replace the recording's tuning file and variance.
    """
    from sshc.config import ControllerConfig, read_controller_config
    from sshc.runtime.config import build_synergy, config_from_dict
    from sshc.synergy.limited import JointLimitedSynergy

    try:
        runtime = config_from_dict(session.metadata["config"])
        g = JointLimitedSynergy(build_synergy(runtime))  # as the runtime builds its controller
    except ValueError as exc:
        raise ValueError(f"{args.recording}: the recorded configuration: {exc}") from None
    c = runtime.controller
    if args.config is not None:
        config = read_controller_config(args.config)
    else:
        config = read_controller_config(c.config) if c.config else ControllerConfig()
    variance = c.feedback_sd**2 if args.feedback_variance is None else args.feedback_variance
    return config.params(g, feedback_variance=variance, dt=runtime.dt)


def _run(args: argparse.Namespace) -> int:
    import numpy as np

    from sshc.diagnostics import filter_innovations, nis_consistency, whiteness

    png = args.plot if args.plot is not None else args.recording.with_suffix(".nis.png")
    if not args.no_plot and not png.parent.is_dir():
        print(f"sshc diagnose: {png.parent} is not a folder", file=sys.stderr)
        return 2
    try:
        session, params = session_model(args)
        start = params.synergy.control_box.clip(_first_position(params, session.feedback))
        rec = filter_innovations(
            params,
            session.feedback,
            session.commands,
            initial_position=start,
            initial_variance=START_VARIANCE,
            commands_once=args.commands_once,
        )
        blocks = {
            "feedback": nis_consistency(
                rec.nis_feedback[:, 0], rec.dof_feedback[:, 0], args.window, args.alpha
            ),
            "commands": nis_consistency(
                rec.nis_commands[:, 0], rec.dof_commands[:, 0], args.window, args.alpha
            ),
        }
        assert rec.standardised is not None
        white = whiteness(
            rec.standardised[:, 0, : params.n_joints], min(args.lags, rec.nis.shape[0] - 1), args.alpha
        )
        live = None
        if session.nis is not None:  # the controller as it ran (NIS_COLUMNS)
            nis = session.nis
            live = {
                "feedback": nis_consistency(nis[:, 0], nis[:, 1], args.window, args.alpha),
                "commands": nis_consistency(nis[:, 2], nis[:, 3], args.window, args.alpha),
            }
            flags = {"feedback": nis[:, 4], "commands": nis[:, 5]}
    except (ValueError, OSError) as exc:
        print(f"sshc diagnose: {exc}", file=sys.stderr)
        return 2
    t = rec.nis.shape[0]
    print(f"{args.recording}: {t} steps, window {args.window} steps, bounds {100 * (1 - args.alpha):g} %")
    print("| block | mean NIS / dof | windows inside | windows above | windows below |")
    print("| --- | --- | --- | --- | --- |")
    for name, c in blocks.items():
        print(
            f"| {name} | {c.mean_ratio:.3f} | {c.fraction_inside:.3f} | "
            f"{int(c.above.sum())} | {int(c.below.sum())} |"
        )
    if live is not None:
        print("as run (the controller's own NIS, recorded live, features on):")
        print("| block | mean NIS / dof | windows inside | windows above | windows below | flagged live |")
        print("| --- | --- | --- | --- | --- | --- |")
        for name, c in live.items():
            flag = flags[name][np.isfinite(flags[name])]
            share = f"{float(np.mean(flag != 0)):.3f}" if flag.size else "-"
            print(
                f"| {name} | {c.mean_ratio:.3f} | {c.fraction_inside:.3f} | "
                f"{int(c.above.sum())} | {int(c.below.sum())} | {share} |"
            )
    print(
        f"whiteness (feedback, lags 1..{white.autocorrelation.shape[0]}): "
        f"{white.fraction_outside:.3f} of the autocorrelations outside +-{white.band:.3f}; "
        f"Ljung-Box p min {float(white.p_value.min()):.3g}"
    )
    if not args.no_plot:
        from sshc.plotting.diagnostics import nis_figure

        dt = params.dt
        panels = [("feedback", blocks["feedback"]), ("commands", blocks["commands"])]
        if live is not None:
            panels.append(("feedback, as run", live["feedback"]))
        fig = nis_figure(panels, dt, str(args.recording))
        try:
            fig.savefig(png)
        except OSError as exc:
            print(f"sshc diagnose: {png}: cannot write ({exc.strerror})", file=sys.stderr)
            return 2
        print(f"wrote {png}")
    return 0


def _first_position(params: Any, feedback: Any) -> Any:
    """The least-squares position of the first complete feedback row (the box's 0 if none)."""
    import numpy as np

    from sshc.synergy.inverse import least_squares_inverse

    g = params.synergy
    zero = g.control_box.clip(np.zeros(params.n_controls))
    rows = np.flatnonzero(np.isfinite(feedback).all(axis=1))
    return zero if rows.size == 0 else least_squares_inverse(g, feedback[rows[0]], zero)


def add_parser(subparsers: Any) -> None:
    """Register ``sshc diagnose RECORDING``."""
    parser = subparsers.add_parser(
        "diagnose",
        help="NIS and whiteness of the filter's innovations on a recorded session",
        description="Run the SSHC filter alone over a recording (or an .npz with feedback (T, N) and "
        "commands (T, M)) and check its innovations: windowed chi-square bounds on the NIS of the "
        "feedback and command blocks, and their whiteness. Seconds for minutes of data.",
    )
    add_model_arguments(parser)
    parser.add_argument("--window", type=int, default=25, help="steps per NIS window (default 25)")
    parser.add_argument(
        "--alpha", type=float, default=0.05, help="two-sided level of the bounds (default 0.05)"
    )
    parser.add_argument("--lags", type=int, default=20, help="autocorrelation lags (default 20)")
    parser.add_argument(
        "--commands-once",
        action="store_true",
        help="condition on each command once (the exact model) instead of the window",
    )
    parser.add_argument("--plot", type=Path, metavar="PNG", help="figure path (default RECORDING.nis.png)")
    parser.add_argument("--no-plot", action="store_true", help="skip the figure")
    parser.set_defaults(func=_run)
