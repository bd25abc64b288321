"""Plain-text tables of :func:`sshc_bench.run.run_benchmark`'s result (microseconds p50 and p99)."""

from __future__ import annotations

from typing import Any

__all__ = [
    "format_batch_table",
    "format_breakdown_table",
    "format_ratio_table",
    "format_step_table",
    "format_table",
]

#: Column headings of the implementations.
_HEADINGS = {
    "default_motion": "default, motion",
    "default_rest": "default, rest",
    "filter": "filter alone",
    "filter_transient": "filter, memo off",
    "dense": "dense ekf",
    "filterpy": "filterpy EKF",
}


def format_step_table(result: dict[str, Any]) -> str:
    """One step per implementation and size: p50 and p99 in microseconds."""
    impls = list(_HEADINGS)
    head = f"{'size':<11}{'n':>4}{'m':>4}" + "".join(f" | {_HEADINGS[i]:>17}" for i in impls)
    sub = f"{'':<19}" + "".join(f" | {'p50':>8}{'p99':>9}" for _ in impls)
    lines = ["one step as a user calls it, microseconds (BLAS 1 thread)", head, sub, "-" * len(head)]
    for name, r in result["sizes"].items():
        cells = "".join(f" | {r[f'{i}_us_p50']:>8.1f}{r[f'{i}_us_p99']:>9.1f}" for i in impls)
        lines.append(f"{name:<11}{r['n_state']:>4}{r['n_meas']:>4}{cells}")
    return "\n".join(lines)


def format_ratio_table(result: dict[str, Any]) -> str:
    """Ratios of medians: the cost of the default features, and both against filterpy."""
    cols = (
        ("default_motion_over_filter", "motion/alone"),
        ("default_rest_over_filter", "rest/alone"),
        ("speedup_vs_filterpy", "fp/alone"),
        ("transient_speedup_vs_filterpy", "fp/memo off"),
        ("speedup_vs_dense", "dense/alone"),
        ("default_motion_speedup_vs_filterpy", "fp/motion"),
        ("default_rest_speedup_vs_filterpy", "fp/rest"),
    )
    head = f"{'size':<11}" + "".join(f" | {label:>12}" for _, label in cols) + f" | {'agreement':>10}"
    lines = [
        "ratios of p50: default controller over the filter alone; filterpy (fp) or dense over ours",
        "(above 1: ours is faster); agreement: largest difference filter/dense/filterpy before timing",
        head,
        "-" * len(head),
    ]
    for name, r in result["sizes"].items():
        cells = "".join(f" | {r[key]:>11.2f}x" for key, _ in cols)
        lines.append(f"{name:<11}{cells} | {r['max_abs_diff']:>10.1e}")
    growth = result.get("growth")
    if growth and growth["exponent"]:
        fits = ", ".join(f"{impl} {k:.2f}" for impl, k in growth["exponent"].items())
        lines += ["", f"cost ~ n^k over n = {growth['n']} ({', '.join(growth['sizes'])}): {fits}"]
    return "\n".join(lines)


def format_breakdown_table(result: dict[str, Any]) -> str:
    """Each default feature alone on the filter: p50 and its ratio to the filter alone."""
    from sshc_bench.single import BREAKDOWN

    cases = [(f, phase) for f in BREAKDOWN for phase in ("motion", "rest")]
    head = f"{'size':<11}" + "".join(f" | {f'{f}, {phase}':>26}" for f, phase in cases)
    lines = [
        "each default feature alone on the filter: p50 microseconds (over the filter alone)",
        head,
        "-" * len(head),
    ]
    for name, r in result["sizes"].items():
        cells = "".join(
            f" | {r[f'{f}_{phase}_us_p50']:>17.1f} ({r[f'{f}_{phase}_over_filter']:>5.2f}x)"
            for f, phase in cases
        )
        lines.append(f"{name:<11}{cells}")
    return "\n".join(lines)


def format_batch_table(batched: dict[str, Any]) -> str:
    """The batch section: per B and case, the batched call against the loop, per controller-step."""
    lines = [
        f"B controllers at size {batched['size']!r} (Monte Carlo trials: one parameter set), one"
        " BatchedSSHC call vs looping SSHController, microseconds",
        f"{'B':>6} {'case':<15} | {'call p50':>10}{'p99':>10}{'us/ctrl':>9}{'ctrl-steps/s':>14}"
        f" | {'loop p50':>11}{'us/ctrl':>9}{'ctrl-steps/s':>14} | {'speedup':>8} {'covs':>5} {'diff':>8}",
    ]
    lines.append("-" * len(lines[-1]))
    for size, cases in batched["by_batch"].items():
        for case, r in cases.items():
            lines.append(
                f"{size:>6} {case:<15} | {r['batched_call_us_p50']:>10.1f}{r['batched_call_us_p99']:>10.1f}"
                f"{r['batched_us_per_controller']:>9.2f}{r['controller_steps_per_s']:>14,.0f}"
                f" | {r['loop_call_us_p50']:>11.1f}{r['loop_us_per_controller']:>9.2f}"
                f"{r['loop_controller_steps_per_s']:>14,.0f} | {r['speedup_vs_loop']:>7.1f}x"
                f" {r['covariances']:>5d} {r['max_abs_diff']:>8.1e}"
            )
    return "\n".join(lines)


def format_table(result: dict[str, Any]) -> str:
    """All sections of the result, and the machine it ran on."""
    parts = [format_step_table(result), format_ratio_table(result)]
    if result["config"].get("breakdown"):
        parts.append(format_breakdown_table(result))
    if "batched" in result:
        parts.append(format_batch_table(result["batched"]))
    m = result["machine"]
    config = result["config"]
    parts.append(
        f"{m['processor']}, {m['cpu_count']} CPUs, load {m['load_average']}, python {m['python']},"
        f" numpy {m['numpy']}, filterpy {m['filterpy']}; {config['steps']} timed steps after"
        f" {config['warmup']} warm-up{' (quick)' if config['quick'] else ''}"
    )
    return "\n\n".join(parts)
