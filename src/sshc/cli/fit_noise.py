"""``sshc fit-noise RECORDING``: fit Q_p, Q_v, R_f and R_c to a recorded session.

Maximises the innovation likelihood of the filter alone (:func:`sshc.diagnostics.fit_noise`),
prints the estimates with their standard errors and (``--write-config FILE``) writes a controller
configuration with them: ``filter.r_f`` (one variance, or one per joint), ``q_p_scale`` relative
to it, ``q_v`` and ``r_c``, whose :meth:`~sshc.config.ControllerConfig.params` are the fit's.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from sshc.cli.diagnose import START_VARIANCE, add_model_arguments, session_model

__all__ = ["add_parser", "fitted_config"]


def _one_variance(matrix: Any, name: str) -> float:
    """``v`` if ``matrix`` is ``v I`` exactly, else a one-line error."""
    import numpy as np

    v = float(matrix[0, 0])
    if not np.array_equal(matrix, v * np.eye(matrix.shape[0])):
        raise ValueError(f"filter.{name}: the fitted matrix is not one variance times I; the file holds one")
    return v


def fitted_config(config: Any, template: Any, fit: Any) -> Any:
    """``config`` with the noise of ``fit`` (a NoiseFit of ``template``, the params of ``config``).

    ``r_f`` is one variance when the fitted ``R_f`` is ``v I``, else one per joint (it must be
    diagonal); ``q_p_scale`` is the file's times the fitted ``Q_p`` factor over the ``R_f`` factor
    (``default_params`` scales ``Q_p`` with the feedback variance).
    """
    import dataclasses

    import numpy as np

    r_f = fit.params.r_f
    diag = np.diag(r_f)
    if not np.array_equal(r_f, np.diag(diag)):
        raise ValueError("filter.r_f: the fitted R_f is not diagonal; the file holds one variance per joint")
    r_f_value: float | tuple[float, ...] = (
        float(diag[0]) if np.all(diag == diag[0]) else tuple(float(v) for v in diag)
    )
    # Q_p = joint-isotropic(q_p_scale * mean(R_f) / 0.3): the file's scale times a_p / (the mean's factor).
    ratio = float(np.mean(np.diag(template.r_f))) / float(np.mean(diag))
    q_p_scale = config.filter.q_p_scale * float(np.exp(fit.log_scale[0])) * ratio
    filt = dataclasses.replace(
        config.filter,
        q_p_scale=q_p_scale,
        q_v=_one_variance(fit.params.q_v, "q_v"),
        r_c=_one_variance(fit.params.r_c, "r_c"),
        r_f=r_f_value,
    )
    return dataclasses.replace(config, filter=filt)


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
            session.feedback,
            session.commands,
            template,
            initial_position=start,
            initial_variance=START_VARIANCE,
            max_iter=args.max_iter,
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
        try:
            config = read_controller_config(args.config) if args.config is not None else ControllerConfig()
            write_controller_config(fitted_config(config, template, fit), args.write)
        except ValueError as exc:
            print(f"sshc fit-noise: {exc}", file=sys.stderr)
            return 2
        except OSError as exc:
            print(f"sshc fit-noise: {args.write}: cannot write ({exc.strerror})", file=sys.stderr)
            return 2
        print(f"wrote {args.write} (filter.r_f, q_p_scale, q_v, r_c: the fitted noise)")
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
    parser.add_argument(
        "--write-config",
        "--write",
        dest="write",
        type=Path,
        metavar="TOML",
        help="write a controller configuration with the fitted noise here (every --config reads it)",
    )
    parser.add_argument("--force", action="store_true", help="replace an existing TOML")
    parser.add_argument("--max-iter", type=int, default=30, help="Newton iterations at most (default 30)")
    parser.set_defaults(func=_run)
