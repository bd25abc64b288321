"""NIS of the default SSHC on the paper's plant: consistent in free motion, flags at an object, a push.

Runs the project's default SSHC (its features on) on the paper's three-finger plant through the
free-motion scenarios (``free``, ``hold_noise``) and the scenarios where the model is wrong (``fig5``:
the slot object stops the fingers; ``off`` and ``along``: a push holds fingers displaced for 1 s),
20 seeds each, and checks the feedback block's windowed NIS (25 steps, 95 % chi-square bounds).
Prints the tables and writes the figure (seed 0).

    PYTHONPATH=src:benchmarks python benchmarks/nis_consistency.py --seeds 20 \
        --figure docs/img/nis_consistency.png
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from sshc import SSHController, default_params, paper_hand, paper_synergy
from sshc.diagnostics import nis_consistency
from sshc.diagnostics.live import InnovationMonitor
from sshc.scenarios import paper
from sshc.scenarios.simulate import Scenario, Trajectory, simulate

WINDOW = 25
#: Joint-space mismatch between the controller's output and the plant beyond which the model is wrong.
ENGAGED = 0.1


def run(
    scenario: Scenario, slot_object: bool, seed: int, noise_sd: float
) -> tuple[Trajectory, np.ndarray, np.ndarray]:
    params = default_params(paper_synergy(), feedback_variance=noise_sd**2)
    monitor = InnovationMonitor(SSHController(params))
    traj = simulate(monitor, paper_hand(slot_object=slot_object, noise_sd=noise_sd), scenario, seed=seed)
    rec = monitor.record()
    return traj, rec.nis_feedback[:, 0], rec.dof_feedback[:, 0]


def wrong_spans(scenario: Scenario, traj: Trajectory) -> np.ndarray:
    """Steps where the model is wrong: a push is on, or the plant is held away from the output."""
    t = scenario.time
    wrong = np.zeros(t.shape, dtype=bool)
    for push in scenario.pushes:
        wrong |= (t >= push.start) & (t < push.stop)
    if scenario.contact is not None:
        wrong |= np.abs(traj.joint_command - traj.actual).max(axis=1) > ENGAGED
    return wrong


def spans(mask: np.ndarray, dt: float) -> list[tuple[float, float]]:
    edges = np.diff(np.concatenate([[0], mask.astype(np.int8), [0]]))
    return [
        (s * dt, e * dt) for s, e in zip(np.flatnonzero(edges == 1), np.flatnonzero(edges == -1), strict=True)
    ]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=20)
    parser.add_argument("--figure", default=None)
    parser.add_argument("--noise-sd", type=float, default=float(np.sqrt(0.3)), help="feedback noise sd")
    parser.add_argument("--window", type=int, default=WINDOW, help="steps per window")
    args = parser.parse_args()
    g = paper_synergy()
    cases = {
        "free": (paper.free(), False),
        "hold_noise": (paper.hold_noise(), False),
        "fig5 (object)": (paper.fig5(), True),
        "off (push)": (paper.off(g), False),
        "along (push)": (paper.along(), False),
    }
    t0 = time.process_time()
    print(
        "| scenario | windows inside (all seeds) | per-seed inside p5 / worst | mean NIS/dof | "
        "flagged while model wrong | flagged otherwise | first flag after onset, s (median / worst) |"
    )
    print("| --- | --- | --- | --- | --- | --- | --- |")
    figure_panels = []
    for name, (scenario, obj) in cases.items():
        inside, ratios, flag_wrong, flag_right, delays = [], [], [], [], []
        n_inside = n_full = 0
        for seed in range(args.seeds):
            traj, nis, dof = run(scenario, obj, seed, args.noise_sd)
            c = nis_consistency(nis, dof, args.window)
            full = np.isfinite(c.window_dof)
            wrong = wrong_spans(scenario, traj)
            # A window is "while wrong" if any of its steps is.
            wrong_window = np.convolve(wrong.astype(float), np.ones(args.window))[: wrong.size] > 0
            inside.append(c.fraction_inside)
            ratios.append(c.mean_ratio)
            n_full += int(full.sum())
            n_inside += int((full & ~c.above & ~c.below).sum())
            if wrong.any():
                flag_wrong.append(float(c.above[full & wrong_window].mean()))
                onset = int(np.argmax(wrong))
                hits = np.flatnonzero(c.above[onset:])
                delays.append(hits[0] * scenario.dt if hits.size else np.inf)
            right = full & ~wrong_window
            flag_right.append(float(c.above[right].mean()) if right.any() else float("nan"))
            if seed == 0:
                figure_panels.append((name, c, spans(wrong, scenario.dt)))
        inside_arr = np.array(inside)
        fw = f"{np.mean(flag_wrong):.2f}" if flag_wrong else "-"
        dl = f"{np.median(delays):.2f} / {np.max(delays):.2f}" if delays else "-"
        print(
            f"| {name} | {n_inside / n_full:.3f} | "
            f"{np.percentile(inside_arr, 5):.3f} / {inside_arr.min():.3f} | "
            f"{np.mean(ratios):.3f} | {fw} | {np.nanmean(flag_right):.3f} | {dl} |"
        )
    print(f"CPU {time.process_time() - t0:.1f} s for {args.seeds} seeds x {len(cases)} scenarios")
    if args.figure:
        from sshc.plotting.diagnostics import nis_figure

        fig = nis_figure(
            [(n, c) for n, c, _ in figure_panels],
            0.02,
            f"Default SSHC, paper's plant (noise sd {args.noise_sd:.3g}): feedback NIS, "
            f"{args.window}-step windows, 95 % bounds",
            events=[s for _, _, s in figure_panels],
        )
        fig.savefig(args.figure)
        print(f"wrote {args.figure}")


if __name__ == "__main__":
    main()
