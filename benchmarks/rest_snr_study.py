"""The rest model's push test with one snr for every direction against each direction's own.

Runs the reproduction's SSHC with the rest model (``sshc_rest`` of ``sshc bound roc``) on the
paper's hand at its noise, with ``RestHold(per_direction=False)`` (one snr, 0.55, for every
direction) and with ``RestHold()`` (each direction the snr of a 0.3 push of its joint), at each
threshold: false alarms over N rests of 5 minutes (in runs of 100, the k-th on seed
``S + 1000 k``, as ``benchmarks/bank_bound_study.py --controller-rests N``) and the claims' along
push over T trials (detected fraction and retained mean, as ``benchmarks/push_detection_study.py``).

    PYTHONPATH=src:benchmarks python benchmarks/rest_snr_study.py --seed 0 --rests 400 --trials 300 \\
        --thresholds 11.5 11.75 12 --modes "per direction"
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np

from sshc.features.rest import RestHold
from sshc.scenarios.bound_study import roc_controller
from sshc.scenarios.push_roc import along_detections, rest_false_alarms, with_rest_model
from sshc.scenarios.reproduce import ReproduceConfig

NOISE_SD = float(np.sqrt(0.3))
MODES = {"one size": False, "per direction": True}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--rests", type=int, default=400, help="5-minute rests per point (0: none)")
    parser.add_argument("--trials", type=int, default=300, help="along trials per point (0: none)")
    parser.add_argument("--thresholds", type=float, nargs="+", default=[12.0])
    parser.add_argument("--modes", nargs="+", choices=sorted(MODES), default=sorted(MODES))
    args = parser.parse_args()
    t0 = time.perf_counter()
    config = ReproduceConfig(seed=args.seed, noise_sd=NOISE_SD)
    base = roc_controller(config, "sshc")
    print(f"rest model, paper's hand, noise sd {NOISE_SD:.3f}, seed {args.seed}")
    print(f"  {'mode':14s}{'threshold':>10s}{'alarms':>8s}{'rests':>7s}{'FA/min':>9s}{'P_D':>7s}{'ret':>7s}")
    for mode in args.modes:
        for threshold in args.thresholds:
            rest = RestHold(threshold=threshold, per_direction=MODES[mode])
            controller = with_rest_model(base, rest)
            alarms = 0
            for run in range(math.ceil(args.rests / 100)):
                counts = rest_false_alarms(
                    controller,
                    NOISE_SD,
                    trials=min(100, args.rests - 100 * run),
                    seed=args.seed + 1000 * run,
                    duration_s=300.0,
                )
                alarms += int(counts.sum())
            rate = alarms / (5.0 * args.rests) if args.rests else float("nan")
            det = ret = float("nan")
            if args.trials:
                runs = along_detections(controller, NOISE_SD, trials=args.trials, seed=args.seed)
                det, ret = float(runs.detected.mean()), float(runs.retained.mean())
            print(
                f"  {mode:14s}{threshold:>10g}{alarms:>8d}{args.rests:>7d}{rate:>9.4f}{det:>7.3f}{ret:>7.3f}"
                f"  ({time.perf_counter() - t0:.0f} s)",
                flush=True,
            )


if __name__ == "__main__":
    main()
