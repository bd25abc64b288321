"""The two Bayes push detectors read at given false-alarm rates, and a controller's ratio to each.

On the paper's hand at its noise, for the ``along`` push (0.3 of the middle finger for 1 s): the
detector told the push's size and direction (:func:`~sshc.scenarios.bound_study.bayes_curve`) and
the one told only its size and that it moves one joint, either way (the bank,
:func:`~sshc.scenarios.bound_study.bank_curve`), each over long rests and many pushes per seed.
Prints, per seed and per false-alarm rate asked, each detector's detection probability and mean
retained fraction there (interpolated in log rate), the Neyman-Pearson bound's detection, and for
each controller point ``RATE:RETAINED`` given the point's retained fraction over each detector's.
With ``--controller-rests N`` it also counts the rest model's (``sshc_rest``) false alarms over
N rests of 5 minutes per seed (in runs of 100: the first those of ``sshc bound roc --controller
sshc_rest --rest-seconds 300 --seed S``, the k-th on seed ``S + 1000 k``) and reads the detectors
at its rate.

    PYTHONPATH=src:benchmarks python benchmarks/bank_bound_study.py --seeds 0 7 11 \\
        --rest-minutes 6000 --trials 8000 --rates 0.006 0.008 --point 0.008:0.366
"""

from __future__ import annotations

import argparse
import json
import math
import time
from typing import Any

import numpy as np

from sshc.scenarios.bound_study import bank_curve, bayes_curve, roc_controller
from sshc.scenarios.push_bound import at_false_alarm_rate, detection_bound
from sshc.scenarios.push_roc import rest_false_alarms
from sshc.scenarios.reproduce import ReproduceConfig

#: Thresholds (nats) spanning about 0.001 to 1 false alarm per minute for both detectors.
THRESHOLDS = tuple(float(x) for x in np.round(np.geomspace(7.0, 19.0, 13), 3))


def _point(text: str) -> tuple[float, float]:
    rate, retained = text.split(":")
    return float(rate), float(retained)


def _read(curve: dict[str, Any], rate: float) -> tuple[float, float]:
    fa = curve["false_alarms_per_min"]
    return (
        at_false_alarm_rate(fa, curve["detection"], rate),
        at_false_alarm_rate(fa, curve["retained_fraction"], rate),
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 7, 11])
    parser.add_argument("--trials", type=int, default=8000, help="pushes per threshold")
    parser.add_argument(
        "--rest-minutes", type=float, default=6000.0, help="rest per threshold (0: no curves)"
    )
    parser.add_argument("--noise-sd", type=float, default=math.sqrt(0.3))
    parser.add_argument("--rates", type=float, nargs="+", default=[0.006, 0.008, 0.01, 0.2])
    parser.add_argument(
        "--point", type=_point, action="append", default=[], metavar="RATE:RETAINED", help="a controller's"
    )
    parser.add_argument("--controller-rests", type=int, default=0, metavar="N", help="rest model's rests")
    parser.add_argument("--json", default=None, metavar="FILE", help="write the curves here")
    args = parser.parse_args()
    settings = {"trials": args.trials, "rest_minutes": args.rest_minutes, "thresholds": THRESHOLDS}
    curves: dict[str, Any] = {}
    for seed in args.seeds:
        start = time.process_time()
        rates = list(args.rates)
        if args.controller_rests > 0:
            alarms = 0
            controller = roc_controller(ReproduceConfig(seed=seed, noise_sd=args.noise_sd), "sshc_rest")
            for run in range(math.ceil(args.controller_rests / 100)):
                counts = rest_false_alarms(
                    controller,
                    args.noise_sd,
                    trials=min(100, args.controller_rests - 100 * run),
                    seed=seed + 1000 * run,
                    duration_s=300.0,
                )
                alarms += int(counts.sum())
            rate = alarms / (5.0 * args.controller_rests)
            rests = args.controller_rests
            print(
                f"seed {seed}: the rest model, {alarms} false alarms in {rests} 5-min rests: {rate:.4f}/min"
            )
            rates.append(rate)
        if args.rest_minutes <= 0.0:
            continue
        known = bayes_curve(args.noise_sd, seed=seed, **settings)
        bank = bank_curve(args.noise_sd, seed=seed, **settings)
        curves[str(seed)] = {"bayes": known, "bayes_bank": bank}
        snr, n = known["snr_per_sample"], known["samples"]
        print(
            f"seed {seed}: {args.trials} pushes, {known['rest_minutes']:g} min of rest per threshold "
            f"({time.process_time() - start:.0f} s CPU)"
        )
        head = f"  {'threshold':>9s}{'known FA/min':>13s}{'P_D':>7s}{'ret':>7s}"
        print(head + f"{'bank FA/min':>12s}{'P_D':>7s}{'ret':>7s}")
        for i, h in enumerate(THRESHOLDS):
            print(
                f"  {h:>9.3f}{known['false_alarms_per_min'][i]:>13.4f}{known['detection'][i]:>7.3f}"
                f"{known['retained_fraction'][i]:>7.3f}{bank['false_alarms_per_min'][i]:>12.4f}"
                f"{bank['detection'][i]:>7.3f}{bank['retained_fraction'][i]:>7.3f}"
            )
        print(f"  {'FA/min':>9s}{'bound P_D':>10s}{'known P_D':>10s}{'ret':>7s}{'bank P_D':>9s}{'ret':>7s}")
        for rate in rates:
            kd, kr = _read(known, rate)
            bd, br = _read(bank, rate)
            bound = float(detection_bound(snr, n, rate))
            print(f"  {rate:>9.4f}{bound:>10.3f}{kd:>10.3f}{kr:>7.3f}{bd:>9.3f}{br:>7.3f}")
        for rate, retained in args.point:
            _, kr = _read(known, rate)
            _, br = _read(bank, rate)
            print(
                f"  point {rate:g}/min, retained {retained:.3f}: ratio to known {retained / kr:.2f}, "
                f"to bank {retained / br:.2f}"
            )
    if args.json:
        with open(args.json, "w", encoding="utf-8") as handle:
            json.dump(curves, handle, indent=1)


if __name__ == "__main__":
    main()
