"""The tables and the run metadata shared by ``sshc faults`` on the paper's hand and on 20-joint hands."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

__all__ = ["TABLE_COUNTS", "TABLE_METRICS", "config_meta", "fault_settings", "format_fault_table"]

#: Metrics shown in the printed table (every metric is in faults.json).
TABLE_METRICS = (
    "pinch_index",
    "pinch_thumb",
    "full_middle",
    "full_index",
    "hold_mismatch",
    "stopped_mismatch",
    "free_mismatch",
    "contact_error",
    "free_closure",
    "full_middle_mismatch",
    "reopen_error",
    "drift_rms",
    "jitter_rms",
)
TABLE_COUNTS = (
    "compared",
    "nonfinite_outputs",
    "limit_violations",
    "motion_after_command_loss",
    "injected",
    "jumps_rejected",
    "joints_gated",
    "blocks_gated",
    "feedback_missing",
    "stuck_samples",
    "commands_rejected",
    "commands_missing",
    "watchdog_trips",
    "hold_steps",
    "output_faults",
    "model_faults",
    "updates_skipped",
    "crashed",
)


def _cell(value: Any) -> str:
    if value is None or (isinstance(value, float) and not np.isfinite(value)):
        return "-"
    return f"{value:.3f}" if abs(value) < 1e4 else f"{value:.3g}"


def format_fault_table(faults: Mapping[str, Mapping[str, Mapping[str, float]]]) -> str:
    """Per fault and controller: clean, faulty and change of each core metric, then the counts."""
    lines: list[str] = []
    for fault, per_controller in faults.items():
        lines.append(f"[{fault}]")
        for name, m in per_controller.items():
            lines.append(f"  {name}: {'metric':22s}{'clean':>10s}{'faulty':>10s}{'change':>10s}")
            for key in TABLE_METRICS:
                if key in m:
                    cells = (m.get(f"{key}_clean"), m.get(key), m.get(f"{key}_change"))
                    lines.append(
                        f"  {'':{len(name) + 2}s}{key:22s}" + "".join(f"{_cell(c):>10s}" for c in cells)
                    )
            counts = ", ".join(f"{k}={_cell(m[k])}" for k in TABLE_COUNTS if k in m)
            lines.append(f"  {'':{len(name) + 2}s}{counts}")
    return "\n".join(lines)


def config_meta(config: Any) -> dict[str, Any]:
    """The study's seed, trials, noise and safety settings, for ``faults.json``."""
    from sshc.controllers.sshc import describe_features, feature_set

    settings = config.safe
    gating = settings.gating
    return {
        "seed": config.seed,
        "trials": config.trials,
        "noise_sd": config.noise_sd,
        "watchdog_s": settings.watchdog_s,
        "max_command": settings.max_command,
        "stuck_samples": settings.stuck_samples,
        "joint_threshold": None if gating is None else gating.joint_threshold,
        "nis_false_alarm": None if gating is None else gating.nis_false_alarm,
        "readmit_after": None if gating is None else gating.readmit_after,
        "features": {"sshc": describe_features(feature_set(faults=settings)), "filter_alone": {}},
    }


def fault_settings(args: Any) -> dict[str, Any]:
    """The study's fault-handling settings from ``--config`` (the rest of the file does not apply)."""
    if args.config is None:
        return {}
    if args.config.fault_handling is None:
        raise ValueError("--config: fault_handling.enabled is false, but the fault study needs it")
    return {"safe": args.config.fault_handling}
