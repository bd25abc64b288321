"""Writing results: atomic file writes and the printed metrics table."""

from __future__ import annotations

import json
import math
import os
import tempfile
from collections.abc import Mapping
from pathlib import Path

from matplotlib.figure import Figure

__all__ = ["format_metrics_table", "save_figure_atomic", "write_json_atomic"]


def _atomic_target(path: Path) -> tuple[int, str]:
    path.parent.mkdir(parents=True, exist_ok=True)
    return tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")


def write_text_atomic(path: Path, text: str) -> None:
    """Write ``text`` (UTF-8) to ``path`` via a temporary file and a rename: never half-written."""
    fd, tmp = _atomic_target(path)
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            fh.write(text)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def write_json_atomic(path: Path, data: object) -> None:
    """Write ``data`` as JSON to ``path`` via a temporary file and a rename: never half-written.

    NaN (an event that never happened) is written as ``null``.
    """

    def clean(obj: object) -> object:
        if isinstance(obj, float) and not math.isfinite(obj):
            return None
        if isinstance(obj, Mapping):
            return {k: clean(v) for k, v in obj.items()}
        if isinstance(obj, (list, tuple)):
            return [clean(v) for v in obj]
        return obj

    write_text_atomic(path, json.dumps(clean(data), indent=2, allow_nan=False) + "\n")


def save_figure_atomic(path: Path, fig: Figure, dpi: int = 200) -> None:
    """Save ``fig`` as PNG to ``path`` via a temporary file and a rename."""
    fd, tmp = _atomic_target(path)
    os.close(fd)
    try:
        fig.savefig(tmp, dpi=dpi, format="png")
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def format_metrics_table(scenarios: Mapping[str, Mapping[str, Mapping[str, float]]]) -> str:
    """A plain-text table: one block per scenario, a row per metric, a column per controller
    (``mean +- sd`` where the sd is known)."""
    lines: list[str] = []
    for scenario, per_controller in scenarios.items():
        names = list(per_controller)
        metrics = [k for k in next(iter(per_controller.values())) if not k.endswith(("_sd", "_missing"))]
        if not metrics or not all(isinstance(per_controller[n].get(metrics[0]), float) for n in names):
            continue
        lines.append(f"[{scenario}]")
        lines.append(f"  {'metric':30s}" + "".join(f"{n:>22s}" for n in names))
        for metric in metrics:
            cells = []
            for n in names:
                value = per_controller[n].get(metric, float("nan"))
                sd = per_controller[n].get(f"{metric}_sd")
                cell = f"{value:.3f}" if sd is None else f"{value:.3f} +- {sd:.3f}"
                cells.append(f"{cell:>22s}")
            lines.append(f"  {metric:30s}" + "".join(cells))
    return "\n".join(lines)
