"""Noise recovery study: fit Q_p, Q_v, R_f, R_c on sessions simulated from the SSHC's own model.

For each hand (the paper's three-finger hand; the MPL hand's 20 joints, its ROC map linearised
at the hold posture so that the model's random walk never leaves the map's domain) and each
session length, 20 seeded sessions are drawn from exactly the model being fitted
(:func:`sshc.diagnostics.simulate_model`) and fitted from a template whose four factors start
1.5, 0.7, 1.3 and 0.8 times the truth (the longer sessions start from the pooled estimate
of the shorter ones and take two Newton passes: the per-session one-step estimates from a
root-n consistent pooled point are what full convergence gives, to well within a standard
error). Prints a markdown table of bias, spread and mean standard error per parameter (relative
to the truth) and the per-seed errors in standard errors.

    PYTHONPATH=src:benchmarks python benchmarks/noise_recovery.py --seeds 20 --minutes 2 10
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time

import numpy as np

from sshc.diagnostics import NOISE_NAMES, fit_noise, scaled_noise, simulate_model
from sshc.estimation.defaults import default_params
from sshc.estimation.model import SSHCParams
from sshc.synergy.linear import LinearSynergy, paper_synergy

START = np.log([1.5, 0.7, 1.3, 0.8])


def paper_truth() -> tuple[SSHCParams, np.ndarray]:
    from sshc.scenarios.paper import HALF_CLOSED

    params = default_params(paper_synergy(), feedback_variance=0.3)
    return dataclasses.replace(params, constrain_to_box=False, clip_output=False), HALF_CLOSED


def mpl_truth() -> tuple[SSHCParams, np.ndarray]:
    from sshc.scenarios.tasks import mpl_task
    from sshc.synergy.builtin import builtin_roc_tables

    task = mpl_task(builtin_roc_tables(), ["Power Grasp", "Tip Grasp"])
    g, hold = task.synergy, np.asarray(task.hold_position, dtype=np.float64)
    jac = np.asarray(g.jacobian(hold), dtype=np.float64)
    origin = np.asarray(g(hold), dtype=np.float64) - jac @ hold
    lin = LinearSynergy(origin, jac, g.control_box, g.joint_limits, g.joint_names)
    params = default_params(lin, feedback_variance=0.05**2, respect_joint_limits=False)
    return dataclasses.replace(params, constrain_to_box=False, clip_output=False), hold


HANDS = {"paper": paper_truth, "mpl": mpl_truth}


def study(
    hand: str,
    minutes: float,
    seeds: int,
    start: np.ndarray | None = None,
    max_iter: int = 30,
    aligned: bool = False,
) -> dict[str, object]:
    truth, start_position = HANDS[hand]()
    steps = round(minutes * 60.0 / truth.dt)
    sims = [simulate_model(truth, steps, seed=seed, start_position=start_position) for seed in range(seeds)]
    feedback = np.concatenate([s.feedback for s in sims], axis=1)
    commands = np.concatenate([s.commands for s in sims], axis=1)
    template = scaled_noise(truth, START)
    t0 = time.perf_counter()
    fits = fit_noise(
        feedback,
        commands,
        template,
        initial_position=start_position,
        start=start,
        tol=2e-3,
        max_iter=max_iter,
        aligned=aligned,
    )
    wall = time.perf_counter() - t0
    true_var = {name: float(np.mean(np.diag(getattr(truth, name)))) for name in NOISE_NAMES}
    rows = {}
    for name in NOISE_NAMES:
        est = np.array([f.variance[name] for f in fits])
        se = np.array([f.variance_se[name] for f in fits])
        err = est - true_var[name]
        rows[name] = {
            "truth": true_var[name],
            "bias_pct": 100.0 * float(err.mean()) / true_var[name],
            "spread_pct": 100.0 * float(err.std(ddof=1)) / true_var[name],
            "mean_se_pct": 100.0 * float(se.mean()) / true_var[name],
            "worst_abs_err_pct": 100.0 * float(np.max(np.abs(err))) / true_var[name],
            "within_1se": float(np.mean(np.abs(err) <= se)),
            "within_2se": float(np.mean(np.abs(err) <= 2 * se)),
            "bias_over_se_of_mean": float(err.mean() / (err.std(ddof=1) / np.sqrt(seeds))),
        }
    return {
        "hand": hand,
        "minutes": minutes,
        "steps": steps,
        "seeds": seeds,
        "joints": truth.n_joints,
        "iterations": fits[0].iterations,
        "converged": fits[0].converged,
        "fit_wall_s": wall,
        "rows": rows,
        "pooled_log_scale": (fits[0].log_scale * 0 + _pooled(fits)).tolist(),
    }


def _pooled(fits: list) -> np.ndarray:  # type: ignore[type-arg]
    """The mean log-factor over the sessions, relative to the template."""
    return np.mean([f.log_scale for f in fits], axis=0)


def table(results: list[dict[str, object]]) -> str:
    lines = [
        "| hand | min | param | truth | bias % | spread % | mean SE % | worst err % | within 1 SE "
        "| within 2 SE |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for res in results:
        for name, row in res["rows"].items():  # type: ignore[attr-defined]
            lines.append(
                f"| {res['hand']} | {res['minutes']:g} | {name} | {row['truth']:.3g} | "
                f"{row['bias_pct']:+.1f} | "
                f"{row['spread_pct']:.1f} | {row['mean_se_pct']:.1f} | {row['worst_abs_err_pct']:.1f} | "
                f"{row['within_1se']:.2f} | {row['within_2se']:.2f} |"
            )
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=20)
    parser.add_argument("--minutes", type=float, nargs="+", default=[2.0, 10.0])
    parser.add_argument("--hands", nargs="+", default=list(HANDS), choices=list(HANDS))
    parser.add_argument("--json", default=None, help="also write the results here")
    parser.add_argument(
        "--one-step-from-truth",
        action="store_true",
        help="no iteration: each session's one-step estimate from the true point (a quick check of "
        "the spread and the standard errors, not a fit from an unknown start)",
    )
    parser.add_argument(
        "--aligned", action="store_true", help="the time-aligned likelihood (faster; biases Q_p)"
    )
    args = parser.parse_args()
    results = []
    for hand in args.hands:
        warm = None
        for minutes in sorted(args.minutes):
            # A warm start is a root-n consistent point: two Newton passes, then each session's
            # one-step estimate, are what the iteration would give at convergence.
            if args.one_step_from_truth:
                res = study(hand, minutes, args.seeds, -START, 1, args.aligned)
            else:
                res = study(hand, minutes, args.seeds, warm, 30 if warm is None else 2, args.aligned)
            warm = np.asarray(res["pooled_log_scale"])
            print(
                f"# {hand} {minutes:g} min: {res['iterations']} iterations, converged {res['converged']}, "
                f"fit {res['fit_wall_s']:.1f} s",
                flush=True,
            )
            results.append(res)
            print(table([res]), flush=True)
    print(table(results))
    if args.json:
        with open(args.json, "w", encoding="utf-8") as fh:
            json.dump(results, fh, indent=1)


if __name__ == "__main__":
    main()
