"""Argument types shared by the subcommands: each refuses bad text with a message argparse prints."""

from __future__ import annotations

import argparse
from collections.abc import Callable
from pathlib import Path

import numpy as np

__all__ = [
    "GLOSSARY_EPILOG",
    "add_config_argument",
    "add_study_arguments",
    "controller_config_file",
    "positive_float",
    "whole_number",
]

#: The pointer to the metrics glossary, shown at the end of each command's ``--help``.
GLOSSARY_EPILOG = (
    "Every metric in the outputs (name, unit, meaning) is listed in docs/metrics.md; a value that "
    "never happened is null in JSON and 'never' or '-' in printed tables."
)


def whole_number(minimum: int) -> Callable[[str], int]:
    """An argparse type: an integer >= ``minimum``."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from None
        if value < minimum:
            raise argparse.ArgumentTypeError(f"must be >= {minimum}, got {value}")
        return value

    return parse


def positive_float(text: str) -> float:
    """An argparse type: a finite number > 0."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not np.isfinite(value) or value <= 0:
        raise argparse.ArgumentTypeError(f"must be a finite number > 0, got {text!r}")
    return value


def controller_config_file(text: str) -> object:
    """An argparse type: a controller configuration file (:mod:`sshc.config`), read and checked."""
    from sshc.config import read_controller_config

    try:
        return read_controller_config(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def add_config_argument(parser: argparse.ArgumentParser, what: str) -> None:
    """``--config FILE``: the SSHC's tuning and features from a TOML file (``what`` it sets here)."""
    parser.add_argument(
        "--config",
        type=controller_config_file,
        metavar="FILE",
        help=f"controller configuration (TOML, sshc.config; write one with sshc config --write FILE): {what}",
    )


def add_study_arguments(
    parser: argparse.ArgumentParser,
    *,
    out: str,
    trials: int | None,
    noise_sd: float | None,
    noise_help: str,
    noise_metavar: str = "X",
) -> None:
    """The options every study command has, worded the same way: ``--out DIR`` (default ``out``),
    ``--trials N`` (default ``trials``; left out when None), ``--seed S`` and ``--noise-sd``
    (default ``noise_sd``, None for the hand's own, described by ``noise_help``)."""
    parser.add_argument("--out", type=Path, default=Path(out), metavar="DIR", help=f"output folder (./{out})")
    if trials is not None:
        parser.add_argument(
            "--trials", type=whole_number(1), default=trials, metavar="N", help=f"seeded trials ({trials})"
        )
    parser.add_argument("--seed", type=whole_number(0), default=0, metavar="S", help="random seed (0)")
    parser.add_argument(
        "--noise-sd", type=positive_float, default=noise_sd, metavar=noise_metavar, help=noise_help
    )
