"""The metrics table a command prints: one block per scenario, a row per metric, a column per
controller. Formatting only; writing files is :mod:`sshc.cli.output`."""

from __future__ import annotations

import math
from collections.abc import Mapping

__all__ = ["format_metrics_table", "format_value"]


def format_value(value: object, metric: str = "") -> str:
    """One table cell: ``never`` for a time that never happened (NaN or ``None`` in a ``*_s``
    metric), ``-`` for any other missing value, else three decimals."""
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "never" if metric.endswith("_s") or "_s_" in metric else "-"
    if isinstance(value, (int, float)):
        return f"{value:.3f}"
    return str(value)


def format_metrics_table(scenarios: Mapping[str, Mapping[str, Mapping[str, float]]]) -> str:
    """A plain-text table: one block per scenario, a row per metric, a column per controller
    (``mean +- sd`` where the sd is known; ``never`` for a time that never happened)."""
    lines: list[str] = []
    for scenario, per_controller in scenarios.items():
        names = list(per_controller)
        metrics = [k for k in next(iter(per_controller.values())) if not k.endswith(("_sd", "_missing"))]
        if not metrics or not all(
            isinstance(per_controller[n].get(metrics[0]), (float, type(None))) for n in names
        ):
            continue
        lines.append(f"[{scenario}]")
        lines.append(f"  {'metric':30s}" + "".join(f"{n:>22s}" for n in names))
        for metric in metrics:
            cells = []
            for n in names:
                value = per_controller[n].get(metric, float("nan"))
                sd = per_controller[n].get(f"{metric}_sd")
                cell = format_value(value, metric)
                if sd is not None and math.isfinite(sd) and cell not in ("never", "-"):
                    cell = f"{cell} +- {sd:.3f}"
                cells.append(f"{cell:>22s}")
            lines.append(f"  {metric:30s}" + "".join(cells))
    return "\n".join(lines)
