"""The stall restart's prior that nothing stopped the hand: free motion against release.

Run from the repository root::

    PYTHONPATH=src:benchmarks python benchmarks/stall_prior_study.py [--priors 0 0.05 0.2 0.5] \\
        [--steps 8000] [--trials 100] [--seed 7]

For each ``StallRestart(no_stall_prior=...)`` (the rest of the default controller unchanged) it
prints, at the paper's noise (variance 0.3) and at encoder noise (sd 0.02, variance 0.0004):

- in continuous free motion (:mod:`free_motion_tracking`'s stream, ``--steps`` steps): the
  stall restarts and the per-step error of the output position (p50, p95, RMS, control units);
- in the release trials of ``sshc bound tails`` (``--trials`` per hold time, ``--seed``): the
  release latency's p95 and worst at each hold time, seconds.
"""

from __future__ import annotations

import argparse
import math

from free_motion_tracking import free_motion, tracking
from sshc import SSHController
from sshc.features.sets import feature_set
from sshc.features.stall import StallRestart
from sshc.scenarios.paper import RELEASE_HOLD_TIMES
from sshc.scenarios.reproduce import ReproduceConfig, make_controllers
from sshc.scenarios.tails import release_tails

NOISE = {"paper's (variance 0.3)": 0.3, "encoder (sd 0.02)": 0.0004}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--priors", type=float, nargs="+", default=[0.0, 0.05, 0.2, 0.5])
    parser.add_argument("--steps", type=int, default=8000)
    parser.add_argument("--trials", type=int, default=100)
    parser.add_argument("--seed", type=int, default=7)
    args = parser.parse_args()
    holds = " / ".join(f"{t:g}" for t in RELEASE_HOLD_TIMES)
    print(f"free motion: {args.steps} steps; release: {args.trials} trials per hold time, seed {args.seed}")
    print(f"{'noise':24s} {'prior':>5} | restarts  p50     p95     RMS    | release p95 at {holds} s (worst)")
    for label, variance in NOISE.items():
        params, stream, where = free_motion(variance, args.steps)
        for prior in args.priors:
            stall = StallRestart(no_stall_prior=prior)
            free = tracking(SSHController(params, features=feature_set(stall=stall)), stream, where)
            config = ReproduceConfig(
                trials=args.trials, seed=args.seed, noise_sd=math.sqrt(variance), stall_restart=stall
            )
            tails = release_tails(config, make_controllers(config)["sshc"])
            p95 = " / ".join(f"{tails[f'T{t:g}']['p95']:.2f}" for t in RELEASE_HOLD_TIMES)
            worst = max(tails[f"T{t:g}"]["worst"] for t in RELEASE_HOLD_TIMES)
            print(
                f"{label:24s} {prior:5g} | {free['stall_restarts']:8.0f} {free['p50']:7.4f} "
                f"{free['p95']:7.4f} "
                f"{free['rms']:7.4f} | {p95} ({worst:.2f})"
            )


if __name__ == "__main__":
    main()
