"""Why pushes at random times in a long rest are detected less often than the claims' along push.

Runs the rest model (``sshc_rest``) on the paper's hand at its noise, batched, and prints the
fraction of 1 s pushes of 0.3 along the middle finger its push test detects:

- one push per trial at a given time into the rest (1 s, as the claims' ``along`` push, and later),
  pushed open (+) or closed (-), counted over three windows of samples: one sample early (from
  the push's first step to the step before its release: how the long sessions counted before),
  the claims' (the feedback, one sample late, shows the push from the step after it began to the
  release's step, inclusive; how both count now), and that with a second more;
- the long sessions' pushed rest (one push per 30 s at random times), per push broken down by its
  way, its slot, its onset inside the slot and whether an earlier push of the trial was detected.

    PYTHONPATH=src:benchmarks python benchmarks/push_detection_study.py --trials 100 --seed 0
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from sshc.controllers.sshc import SSHController
from sshc.plants.batched import BatchedKinematicHand
from sshc.scenarios.bound_study import roc_controller
from sshc.scenarios.long_sessions import (
    DT,
    SessionRecord,
    push_session,
    random_push_starts,
    rest_session,
    run_session,
)
from sshc.scenarios.long_study import LongSessionConfig, long_controller, paper_study_hand
from sshc.scenarios.push_roc import along_detections
from sshc.scenarios.reproduce import ReproduceConfig
from sshc.scenarios.trials import trial_seeds

NOISE_SD = float(np.sqrt(0.3))


def _windows(record: SessionRecord, starts: np.ndarray, length: int) -> dict[str, np.ndarray]:
    """Detected (B, K) one sample early, [s, s + length), in the claims' window [s + 1, s + length]
    and in it with a second after the release, [s + 1, s + length + 50]."""
    b, k = starts.shape
    out = {name: np.zeros((b, k), dtype=bool) for name in ("early", "claims", "claims+1s")}
    rows = np.arange(b)
    for j in range(k):
        s = starts[:, j]
        for name, lo, hi in (
            ("early", 0, length),
            ("claims", 1, length + 1),
            ("claims+1s", 1, length + 51),
        ):
            for i in rows:
                out[name][i, j] = record.restarts[i, s[i] + lo : s[i] + hi].any()
    return out


def single_push(trials: int, seed: int, onset_s: float, sign: float) -> dict[str, float]:
    """One push at ``onset_s`` into a rest, of way ``sign``: detected fractions per window."""
    hand = paper_study_hand()
    config = LongSessionConfig(seed=seed, trials=trials)
    ctl = long_controller("sshc_rest", hand.synergy, NOISE_SD**2, trials, rest=config.rest_hold())
    plant = BatchedKinematicHand(hand.plant(NOISE_SD), trials)
    start = round(onset_s / DT)
    starts = np.full((trials, 1), start, dtype=np.int64)
    pushes = push_session(starts, sign * hand.push_direction, hand.push_size)
    commands = rest_session((onset_s + 3.0) / 60.0, hand.hold.shape[0])
    seeds = trial_seeds(seed, 140 + round(onset_s), trials, 0 if sign > 0 else 1)
    record = run_session(ctl, plant, hand.hold, commands, seeds, pushes=pushes)
    det = _windows(record, starts, pushes.length)
    return {name: float(v.mean()) for name, v in det.items()}


def pushed_rest(trials: int, seed: int, minutes: float) -> dict[str, object]:
    """The long sessions' pushed rest, per push: detected (both windows), way, slot, onset."""
    hand = paper_study_hand()
    config = LongSessionConfig(seed=seed, trials=trials, push_minutes=minutes)
    ctl = long_controller("sshc_rest", hand.synergy, NOISE_SD**2, trials, rest=config.rest_hold())
    plant = BatchedKinematicHand(hand.plant(NOISE_SD), trials)
    starts = random_push_starts(trials, minutes, seed)
    pushes = push_session(starts, hand.push_direction, hand.push_size)
    commands = rest_session(minutes, hand.hold.shape[0])
    record = run_session(ctl, plant, hand.hold, commands, trial_seeds(seed, 102, trials), pushes=pushes)
    det = _windows(record, starts, pushes.length)
    assert record.push_signs is not None
    signs = record.push_signs
    slot = np.broadcast_to(np.arange(starts.shape[1]), starts.shape)
    onset = starts * DT - slot * 30.0
    earlier = np.cumsum(det["claims"], axis=1) - det["claims"] > 0
    out: dict[str, object] = {"pushes": int(starts.size)}
    for name, v in det.items():
        out[name] = float(v.mean())
    groups = {
        "way +": signs > 0,
        "way -": signs < 0,
        "slot 0": slot == 0,
        "slots 1+": slot > 0,
        "onset 5-10 s": onset < 10.0,
        "onset 10-17 s": (onset >= 10.0) & (onset < 17.0),
        "onset 17-24 s": onset >= 17.0,
        "no earlier detection": ~earlier,
        "an earlier detection": earlier,
    }
    for label, mask in groups.items():
        n = int(mask.sum())
        out[label] = (n, float(det["claims"][mask].mean()) if n else float("nan"))
    return out


def claims_along(trials: int, seed: int) -> dict[str, tuple[float, float]]:
    """The claims' along push (:func:`~sshc.scenarios.push_roc.along_detections`, the
    reproduction's seeds) with the reproduction's SSHC with the rest model, and with the long
    sessions' ``sshc_rest``: detected fraction and mean retained fraction."""
    config = ReproduceConfig(seed=seed, trials=trials, noise_sd=NOISE_SD)
    hand = paper_study_hand()
    batched = long_controller("sshc_rest", hand.synergy, NOISE_SD**2)
    controllers = {
        "reproduction's SSHC, rest model": roc_controller(config, "sshc_rest"),
        "long sessions' sshc_rest": SSHController(batched.params[0], features=batched.features),
    }
    out: dict[str, tuple[float, float]] = {}
    for name, ctl in controllers.items():
        runs = along_detections(ctl, NOISE_SD, trials=trials, seed=seed)
        out[name] = (float(runs.detected.mean()), float(runs.retained.mean()))
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--trials", type=int, default=100)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--minutes", type=float, default=5.0, help="the pushed rest's length")
    parser.add_argument("--onsets", type=float, nargs="*", default=[1.0, 5.0, 15.0, 25.0])
    parser.add_argument("--no-pushed-rest", action="store_true", help="skip the pushed rest")
    args = parser.parse_args()
    t0 = time.perf_counter()
    print(f"rest model, paper's hand, noise sd {NOISE_SD:.3f}, {args.trials} trials, seed {args.seed}")
    print("the claims' along push (reproduction's seeds): detected, retained")
    for name, (det, ret) in claims_along(args.trials, args.seed).items():
        print(f"  {name:34s} {det:.3f}  {ret:.3f}  ({time.perf_counter() - t0:.0f} s)", flush=True)
    print("single push: onset s, way, detected (one sample early / claims window / claims + 1 s)")
    for onset in args.onsets:
        for sign in (1.0, -1.0):
            d = single_push(args.trials, args.seed, onset, sign)
            print(
                f"  {onset:5.1f} {'+' if sign > 0 else '-'}  {d['early']:.3f} / {d['claims']:.3f} / "
                f"{d['claims+1s']:.3f}  ({time.perf_counter() - t0:.0f} s)",
                flush=True,
            )
    if args.no_pushed_rest:
        return
    rest = pushed_rest(args.trials, args.seed, args.minutes)
    print(
        f"pushed rest, {rest['pushes']} pushes: detected {rest['early']:.3f} (one sample early) / "
        f"{rest['claims']:.3f} (claims) / {rest['claims+1s']:.3f} (claims + 1 s)"
    )
    for label, value in rest.items():
        if isinstance(value, tuple):
            print(f"  {label:22s} n={value[0]:5d}  detected (claims window) {value[1]:.3f}")
    print(f"({time.perf_counter() - t0:.0f} s)")


if __name__ == "__main__":
    main()
