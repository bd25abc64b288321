"""How well the controllers track a hand in continuous free motion, and what the stall restart does there.

Run from the repository root::

    PYTHONPATH=src:benchmarks python benchmarks/free_motion_tracking.py [--steps 20000] \\
        [--variances 0.3 0.0025 0.0004]

The stream is the benchmark's motion (:func:`sshc_bench.models.motion_stream`, seed 1, the paper's
hand): every control coordinate commanded back and forth across the box with 5 % noise on the
command, the hand following the command and kept inside the box, nothing else stopping it, the
feedback delayed by ``d_f + d_c`` with noise of the given variance (0.3: the paper's). Per
controller (the default; the default without the stall restart; the paper's filter alone) it
prints the per-step error of the output position (Eq. 19) against where the command has put the
hand, after 1000 steps of warm-up (p50, p95, worst and RMS, control units), the stall restarts and
the gated joints.
"""

from __future__ import annotations

import argparse
from typing import Any

import numpy as np

import sshc_bench.models as bench_models
from sshc import SSHController
from sshc.features.sets import feature_set
from sshc_bench.models import make_controller, make_params, motion_stream

WARM_UP = 1000


def free_motion(variance: float, steps: int) -> tuple[Any, Any, np.ndarray]:
    """The paper's parameters, the motion stream at feedback noise ``variance`` and where the
    command puts the hand at each step ``(steps, M)``."""
    saved = bench_models.FEEDBACK_VARIANCE
    bench_models.FEEDBACK_VARIANCE = variance
    try:
        params = make_params("paper", 0)
        stream = motion_stream(params, steps, np.random.default_rng(1))
    finally:
        bench_models.FEEDBACK_VARIANCE = saved
    box = params.synergy.control_box
    where = np.empty_like(stream.command)
    p = box.clip(np.zeros(params.n_controls))
    for k in range(steps):
        p = box.clip(p + params.dt * stream.command[k])
        where[k] = p
    return params, stream, where


def tracking(ctl: SSHController, stream: Any, where: np.ndarray) -> dict[str, float]:
    """``ctl``'s per-step error figures on ``stream`` after the warm-up, and its counts."""
    position = np.empty_like(where)
    for k in range(where.shape[0]):
        ctl.step(stream.feedback[k], stream.command[k])
        position[k] = ctl.position
    error = np.abs(position[WARM_UP:] - where[WARM_UP:])
    summary = ctl.summary()
    return {
        "p50": float(np.median(error)),
        "p95": float(np.percentile(error, 95)),
        "worst": float(error.max()),
        "rms": float(np.sqrt(np.mean(error**2))),
        "stall_restarts": summary.get("stall_restarts", 0.0),
        "joints_gated": summary.get("joints_gated", 0.0),
    }


def measure(variance: float, steps: int) -> dict[str, dict[str, float]]:
    """Each controller's error figures and counts at feedback noise ``variance``."""
    params, stream, where = free_motion(variance, steps)
    controllers = {
        "default": make_controller(params, default=True),
        "default, no stall restart": SSHController(params, features=feature_set(stall=False)),
        "filter alone": make_controller(params, default=False),
    }
    return {name: tracking(ctl, stream, where) for name, ctl in controllers.items()}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=20000)
    parser.add_argument("--variances", type=float, nargs="+", default=[0.3, 0.0025, 0.0004])
    args = parser.parse_args()
    print(f"paper's hand, {args.steps} steps ({args.steps * 0.02:g} s), error after {WARM_UP} steps")
    columns = ("p50", "p95", "worst", "rms", "restarts", "gated")
    print(f"{'variance':>9} {'controller':28s} " + " ".join(f"{c:>8}" for c in columns))
    for variance in args.variances:
        for name, row in measure(variance, args.steps).items():
            print(
                f"{variance:9g} {name:28s} {row['p50']:8.4f} {row['p95']:8.4f} {row['worst']:8.3f} "
                f"{row['rms']:8.4f} {row['stall_restarts']:8.0f} {row['joints_gated']:8.0f}"
            )


if __name__ == "__main__":
    main()
