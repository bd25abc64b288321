"""The default step over the filter alone on many input streams, not one: its spread and its worst.

Run from the repository root::

    PYTHONPATH=src:benchmarks python benchmarks/stream_spread.py [--size paper] [--streams 10]

``sshc bench`` times each size on one pair of input streams (motion and rest, drawn from its
seed). The default controller's cost depends on what its features meet in them: readings left
out in a cluster send the covariance off the factor memo's fixed point for several hundred steps
(an outlier, a reading left out alone, does not). This script runs ``sshc bench``'s timing of one
size (the same steppers, interleaved in one process, 3000 timed steps after 1000 of warm-up) on
``--streams`` seeds in turn, and prints, per seed, the p50 ratios of the default in motion and at
rest over the filter alone, with the readings the default's jump test and gate left out and the
push and stall restarts it made on the same streams; then the median and the worst ratio over the
seeds.
"""

from __future__ import annotations

import argparse

import numpy as np

from sshc_bench.models import make_controller, make_params, rest_position
from sshc_bench.run import DEFAULT_SEED
from sshc_bench.single import bench_size, bench_streams

#: Steps ``sshc bench`` times after its warm-up, and the warm-up.
STEPS, WARMUP = 3000, 1000


def _events(size: str, seed: int) -> dict[str, float]:
    """What the default meets on the streams :func:`bench_size` draws from ``seed``: readings its
    jump test and its gate left out in motion and at rest, and its restarts."""
    params = make_params(size, seed)
    total = STEPS + WARMUP
    motion, rest, lead = bench_streams(params, total, seed + 1)  # bench_size's streams
    moving = make_controller(params, default=True)
    for k in range(total):
        moving.step(motion.feedback[k], motion.command[k])
    resting = make_controller(params, default=True)
    resting.reset(rest_position(params))
    for k in range(lead + total):
        resting.step(rest.feedback[k], rest.command[k])
    a, b = moving.summary(), resting.summary()
    return {
        "left_motion": a["joints_gated"] + a["jumps_rejected"],
        "left_rest": b["joints_gated"] + b["jumps_rejected"],
        "stall_motion": a["stall_restarts"],
        "push_rest": b["push_restarts"],
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--size", default="paper")
    parser.add_argument("--streams", type=int, default=10)
    parser.add_argument("--seed", type=int, default=DEFAULT_SEED)
    args = parser.parse_args()
    if args.streams < 1:
        parser.error(f"--streams: must be >= 1, got {args.streams}")
    print(f"{args.size}: p50 over the filter alone, {STEPS} timed steps after {WARMUP}, one seed per row")
    print(
        "seed        motion    rest | left out (motion, rest)  stall restarts  push restarts | alone p50 us"
    )
    motion, rest = [], []
    for k in range(args.streams):
        seed = args.seed + k
        timed = bench_size(args.size, steps=STEPS, warmup=WARMUP, seed=seed)
        seen = _events(args.size, seed)
        motion.append(timed["default_motion_over_filter"])
        rest.append(timed["default_rest_over_filter"])
        print(
            f"{seed:<10d} {motion[-1]:6.2f}x {rest[-1]:6.2f}x | "
            f"{seen['left_motion']:6.0f} {seen['left_rest']:6.0f}            "
            f"{seen['stall_motion']:9.0f}       {seen['push_rest']:9.0f}     | {timed['filter_us_p50']:8.1f}",
            flush=True,
        )
    for name, values in (("motion", motion), ("rest", rest)):
        a = np.array(values)
        print(
            f"{name:6s}: median {np.median(a):.2f}x, worst {a.max():.2f}x, best {a.min():.2f}x"
            f" over {a.size} streams"
        )


if __name__ == "__main__":
    main()
