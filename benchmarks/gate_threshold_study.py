"""The innovation gate's per-joint threshold: set per joint (today's 4 sigma) or per step.

Run from the repository root::

    PYTHONPATH=src:benchmarks python benchmarks/gate_threshold_study.py [--seeds 5] [--trials 3]

The default gate rejects a joint whose leave-one-out standardised residual exceeds 4 standard
deviations: a false-alarm probability of 6.3e-5 per joint and step, so a hand of N joints at 50 Hz
rejects a clean reading every 105 s / (N / 3). A threshold set for a false-alarm probability per
step instead (``alpha``, shared by the N joints, as the block gate's ``nis_false_alarm`` is) is
``Phi^-1(1 - alpha / (2 N))``: 4.15 sigma on the paper's 3 joints and 4.56 on 20 at
``alpha = 1e-4``. Measured for both, with the default controller otherwise:

- at rest on the benchmark's rest streams (``sshc_bench``; ``--seeds`` seeds, 4000 steps after the
  lead, the paper's size and ``mpl``): clean readings rejected per minute, and the share of steps
  whose covariance the factor memo did not hold (counted where the kernel makes a memo entry);
- the fault study on the paper's hand (``--trials`` trials): per fault, the joints gated and the
  headline metrics' changes against the clean runs.

Nothing here changes the default; the output is for ``docs/performance.md``.
"""

from __future__ import annotations

import argparse
import math
from typing import Any

from scipy.special import ndtri

from sshc.controllers.sshc import SSHController
from sshc.estimation.kernels import structured
from sshc.features.faults import FaultHandling
from sshc.features.gating import Gating
from sshc.features.sets import feature_set
from sshc.scenarios.fault_study import STUDY_SETTINGS, FaultConfig, run_faults
from sshc.scenarios.fault_tasks import paper_fault_task
from sshc_bench.models import make_params, rest_position
from sshc_bench.run import DEFAULT_SEED
from sshc_bench.single import bench_streams

#: False-alarm probability per step of the per-step threshold.
ALPHA = 1e-4
#: Steps at rest measured after the lead.
REST_STEPS = 4000


def per_step_threshold(n_joints: int, alpha: float = ALPHA) -> float:
    """The per-joint threshold (standard deviations) at which ``n_joints`` two-sided tests reject
    a clean step with probability ``alpha`` (Bonferroni)."""
    return float(ndtri(1.0 - alpha / (2.0 * n_joints)))


def _rest(size: str, threshold: float, seeds: int) -> tuple[float, float]:
    """Clean readings rejected per minute and the share of steps whose covariance the memo did not hold."""
    gated = off = steps = 0.0
    minutes = 0.0
    for k in range(seeds):
        params = make_params(size, DEFAULT_SEED + k)
        _, rest, lead = bench_streams(params, REST_STEPS, DEFAULT_SEED + k + 1)
        faults = FaultHandling(gating=Gating(joint_threshold=threshold))
        ctl = SSHController(params, features=feature_set(faults=faults))
        ctl.reset(rest_position(params))
        for t in range(lead):
            ctl.step(rest.feedback[t], rest.command[t])
        before = ctl.summary()["joints_gated"]
        entry, misses = structured._memo_entry, [0]

        def counted(*a: Any, _entry: Any = entry, _misses: list[int] = misses, **k: Any) -> Any:
            _misses[0] += 1  # a covariance the memo did not hold
            return _entry(*a, **k)

        structured._memo_entry = counted
        try:
            for t in range(lead, lead + REST_STEPS):
                ctl.step(rest.feedback[t], rest.command[t])
        finally:
            structured._memo_entry = entry
        off += misses[0]
        gated += ctl.summary()["joints_gated"] - before
        steps += REST_STEPS
        minutes += REST_STEPS * params.dt / 60.0
    return gated / minutes, off / steps


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=5)
    parser.add_argument("--trials", type=int, default=3)
    args = parser.parse_args()
    if args.seeds < 1 or args.trials < 1:
        parser.error("--seeds and --trials: must be >= 1")
    print("at rest, the benchmark's rest streams (clean readings rejected per minute; steps the memo missed)")
    for size in ("paper", "mpl"):
        n = make_params(size, DEFAULT_SEED).n_joints
        for name, threshold in (("per joint, 4 sigma", 4.0), (f"per step, {ALPHA:g}", per_step_threshold(n))):
            per_minute, share = _rest(size, threshold, args.seeds)
            print(
                f"  {size:5s} N={n:2d}  {name:18s} ({threshold:.2f} sigma):"
                f" {per_minute:6.2f} / min, {share:6.1%}"
            )
    task = paper_fault_task()
    n = task.synergy.n_joints
    results = {}
    for name, threshold in (("per joint", 4.0), ("per step", per_step_threshold(n))):
        safe = FaultHandling(
            gating=Gating(joint_threshold=threshold), stuck_samples=STUDY_SETTINGS.stuck_samples
        )
        results[name], _ = run_faults(task, FaultConfig(trials=args.trials, safe=safe, controllers=("sshc",)))
    print(f"\nthe fault study, paper's hand, {args.trials} trials (per joint 4 sigma | per step {ALPHA:g})")
    for fault, per in results["per joint"].items():
        a, b = per["sshc"], results["per step"][fault]["sshc"]
        changes = sorted(k for k in a if k.endswith("_change"))
        cells = ", ".join(
            f"{k[: -len('_change')]} {a[k]:+.4f} | {b[k]:+.4f}" for k in changes if math.isfinite(a[k])
        )
        print(f"  {fault:16s} gated {a['joints_gated']:7.1f} | {b['joints_gated']:7.1f};  {cells}")


if __name__ == "__main__":
    main()
