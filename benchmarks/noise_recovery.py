"""Noise recovery study: fit Q_p, Q_v, R_f, R_c on sessions simulated from the SSHC's own model.

For each hand (the paper's three-finger hand; the MPL hand's 20 joints, its ROC map linearised
at the hold posture so that the model's random walk never leaves the map's domain) and each
session length, 20 seeded sessions are drawn from exactly the model being fitted
(:func:`sshc.diagnostics.simulate_model`) and each is fitted on its own, to its own maximum of
the exact likelihood (``fit_noise(..., separately=True)``), from a template whose four factors
start 1.5, 0.7, 1.3 and 0.8 times the truth. Prints a markdown table per parameter: the truth,
the mean and sd over seeds of the fitted / true ratio, the mean reported standard error (as a
ratio to the truth), the sd over the mean SE, and the fraction of seeds within 1 and 2 of their
own standard errors, in the variance and in its logarithm.

    PYTHONPATH=src:benchmarks python benchmarks/noise_recovery.py --seeds 20 --minutes 2 10

``--first-seed 100 --seeds 100`` checks on seeds not looked at before; ``--start-from-data`` starts
each filter where ``sshc fit-noise`` does on a recording (the first feedback, a wide prior)
instead of at the model's known start.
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
    *,
    first_seed: int = 0,
    max_iter: int = 30,
    aligned: bool = False,
    pooled: bool = False,
    start_from_data: bool = False,
) -> dict[str, object]:
    truth, start_position = HANDS[hand]()
    steps = round(minutes * 60.0 / truth.dt)
    sims = [
        simulate_model(truth, steps, seed=seed, start_position=start_position)
        for seed in range(first_seed, first_seed + seeds)
    ]
    feedback = np.concatenate([s.feedback for s in sims], axis=1)
    commands = np.concatenate([s.commands for s in sims], axis=1)
    template = scaled_noise(truth, START)
    initial, variance = start_position, 1e-4
    if start_from_data:  # as sshc fit-noise starts on a recording: its first feedback, a wide prior
        from sshc.cli.diagnose import START_VARIANCE, _first_position

        initial = np.stack([_first_position(truth, feedback[:, s]) for s in range(seeds)])
        variance = START_VARIANCE
    t0 = time.process_time()
    fits = fit_noise(
        feedback,
        commands,
        template,
        initial_position=initial,
        initial_variance=variance,
        tol=2e-3,
        max_iter=max_iter,
        aligned=aligned,
        separately=not pooled,
    )
    cpu = time.process_time() - t0
    true_var = {name: float(np.mean(np.diag(getattr(truth, name)))) for name in NOISE_NAMES}
    rows = {}
    for i, name in enumerate(NOISE_NAMES):
        ratio = np.array([f.variance[name] for f in fits]) / true_var[name]
        se = np.array([f.variance_se[name] for f in fits]) / true_var[name]
        log_err = np.array([f.log_scale[i] for f in fits]) - (-START[i])  # log(fitted / true)
        log_se = np.array([f.log_scale_se[i] for f in fits])
        rows[name] = {
            "truth": true_var[name],
            "ratio_mean": float(ratio.mean()),
            "ratio_sd": float(ratio.std(ddof=1)),
            "se_mean": float(se.mean()),
            "sd_over_se": float(ratio.std(ddof=1) / se.mean()),
            "ratio_min": float(ratio.min()),
            "ratio_max": float(ratio.max()),
            "within_1se": float(np.mean(np.abs(ratio - 1.0) <= se)),
            "within_2se": float(np.mean(np.abs(ratio - 1.0) <= 2 * se)),
            "log_within_1se": float(np.mean(np.abs(log_err) <= log_se)),
            "log_within_2se": float(np.mean(np.abs(log_err) <= 2 * log_se)),
            "bias_over_se_of_mean": float((ratio.mean() - 1.0) / (ratio.std(ddof=1) / np.sqrt(seeds))),
            "per_seed_ratio": ratio.tolist(),
            "per_seed_se": se.tolist(),
        }
    return {
        "hand": hand,
        "minutes": minutes,
        "steps": steps,
        "seeds": seeds,
        "first_seed": first_seed,
        "joints": truth.n_joints,
        "iterations_max": max(f.iterations for f in fits),
        "converged": sum(f.converged for f in fits),
        "fit_cpu_s": cpu,
        "likelihood": "aligned" if aligned else "exact",
        "per_seed": "pooled one-step" if pooled else "own maximum",
        "start": "first feedback, variance 1" if start_from_data else "the model's",
        "rows": rows,
    }


def table(results: list[dict[str, object]]) -> str:
    lines = [
        "| hand | min | param | truth | fitted/true mean | sd | mean SE | sd / SE | min - max "
        "| within 1 SE | within 2 SE | log: 1 SE | log: 2 SE |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for res in results:
        for name, row in res["rows"].items():  # type: ignore[attr-defined]
            lines.append(
                f"| {res['hand']} | {res['minutes']:g} | {name} | {row['truth']:.3g} | "
                f"{row['ratio_mean']:.3f} | {row['ratio_sd']:.3f} | {row['se_mean']:.3f} | "
                f"{row['sd_over_se']:.2f} | {row['ratio_min']:.3f} - {row['ratio_max']:.3f} | "
                f"{row['within_1se']:.2f} | {row['within_2se']:.2f} | "
                f"{row['log_within_1se']:.2f} | {row['log_within_2se']:.2f} |"
            )
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=20)
    parser.add_argument("--first-seed", type=int, default=0, help="seeds FIRST .. FIRST + SEEDS - 1")
    parser.add_argument("--minutes", type=float, nargs="+", default=[2.0, 10.0])
    parser.add_argument("--hands", nargs="+", default=list(HANDS), choices=list(HANDS))
    parser.add_argument("--json", default=None, help="also write the results here")
    parser.add_argument(
        "--aligned", action="store_true", help="the time-aligned likelihood (faster; biases Q_p)"
    )
    parser.add_argument(
        "--start-from-data",
        action="store_true",
        help="start each filter where sshc fit-noise does (the first feedback, a wide prior), "
        "not at the model's known start",
    )
    parser.add_argument(
        "--pooled",
        action="store_true",
        help="each seed one Newton step from the pooled estimate instead of its own maximum",
    )
    args = parser.parse_args()
    results = []
    for hand in args.hands:
        for minutes in sorted(args.minutes):
            res = study(
                hand,
                minutes,
                args.seeds,
                first_seed=args.first_seed,
                aligned=args.aligned,
                pooled=args.pooled,
                start_from_data=args.start_from_data,
            )
            print(
                f"# {hand} {minutes:g} min, seeds {args.first_seed}-{args.first_seed + args.seeds - 1}, "
                f"{res['likelihood']} likelihood, {res['per_seed']}, start {res['start']}: "
                f"{res['converged']}/{res['seeds']} converged, at most {res['iterations_max']} "
                f"iterations, {res['fit_cpu_s']:.1f} s CPU",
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
