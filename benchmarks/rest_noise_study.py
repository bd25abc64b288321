"""The rest model when the feedback is quieter or noisier than the ``R_f`` the filter assumes.

Runs the reproduction's SSHC (its ``R_f`` the paper's 0.3, whatever the plant's noise) on plants
of other noise, with the noise measured over the rest used where it is far from ``R_f``
(``RestHold()``, ``noise_ratio=2``) and without (``noise_ratio=inf``: ``R_f`` alone): over
``--trials`` trials, the claims' along push (detected fraction, retained mean, p5 and worst) and
the false alarms over as many rests of ``--rest-seconds``.

    PYTHONPATH=src:benchmarks python benchmarks/rest_noise_study.py --seed 7 --trials 100 \\
        --noise-sd 0 0.05 0.2 1.5
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np

from sshc.controllers.sshc import SSHController
from sshc.features.rest import RestHold
from sshc.scenarios.push_roc import along_detections, rest_false_alarms, with_rest_model
from sshc.scenarios.reproduce import ReproduceConfig, make_controllers

RATIOS = {"measured": 2.0, "R_f only": math.inf}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--seed", type=int, default=7)
    parser.add_argument("--trials", type=int, default=100)
    parser.add_argument("--rest-seconds", type=float, default=300.0)
    parser.add_argument("--noise-sd", type=float, nargs="+", default=[0.0, 0.05, 0.2, 1.5])
    parser.add_argument("--modes", nargs="+", choices=sorted(RATIOS), default=sorted(RATIOS))
    args = parser.parse_args()
    t0 = time.perf_counter()
    base = make_controllers(ReproduceConfig(seed=args.seed))["sshc"]
    if not isinstance(base, SSHController):
        raise SystemExit("the reproduction's 'sshc' is not an SSHController")
    minutes = args.rest_seconds / 60.0
    print(f"seed {args.seed}, {args.trials} trials; R_f = 0.3 (sd 0.548); false alarms per {minutes:g} min")
    for sd in args.noise_sd:
        for mode in args.modes:
            ctl = with_rest_model(base, RestHold(noise_ratio=RATIOS[mode]))
            along = along_detections(ctl, sd, trials=args.trials, seed=args.seed)
            alarms = rest_false_alarms(
                ctl, sd, trials=args.trials, seed=args.seed, duration_s=args.rest_seconds
            )
            r = along.retained
            print(
                f"plant sd {sd:<5g} {mode:9s} detected {along.detected.mean():.2f}, retained {r.mean():.3f} "
                f"(p5 {np.quantile(r, 0.05):.3f}, worst {r.min():.3f}); false alarms {alarms.mean():.3f} "
                f"(worst rest {alarms.max():.0f})",
                flush=True,
            )
    print(f"({time.perf_counter() - t0:.0f} s)")


if __name__ == "__main__":
    main()
