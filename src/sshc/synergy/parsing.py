"""Strict number parsing for the file readers: plain decimal text only.

Python's ``float`` and ``int`` accept more than a data file should mean: ``"1_4"`` is 14,
``"١٤"`` (Arabic-Indic digits) is 14, and surrounding whitespace of any kind is dropped. The
readers take a number only when it is written the plain way: an optional sign, ASCII digits, an
optional fraction and exponent (``inf`` and ``nan`` are recognised, so that the caller can say
that they are not finite), with spaces or tabs around it.
"""

from __future__ import annotations

import re

__all__ = ["parse_float", "parse_int"]

_FLOAT = re.compile(r"[+-]?(?:(?:[0-9]+(?:\.[0-9]*)?|\.[0-9]+)(?:[eE][+-]?[0-9]+)?|inf|infinity|nan)", re.I)
_INT = re.compile(r"[+-]?[0-9]+")
_BLANK = " \t\r\n"


def parse_float(text: str) -> float:
    """``text`` as a float; ``ValueError`` unless it is a plain decimal number (or inf/nan)."""
    core = text.strip(_BLANK)
    if _FLOAT.fullmatch(core) is None:
        raise ValueError(f"not a number: {text!r}")
    return float(core)


def parse_int(text: str) -> int:
    """``text`` as an integer; ``ValueError`` unless it is plain decimal digits with a sign."""
    core = text.strip(_BLANK)
    if _INT.fullmatch(core) is None:
        raise ValueError(f"not an integer: {text!r}")
    return int(core)
