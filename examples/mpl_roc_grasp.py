"""The MPL hand driven by its ROC grasps: close a Power Grasp, hold, open again.

The control space has two coordinates, Power Grasp (p1) and Tip Grasp (p2), each in [0, 1] (the
ROC tables of MiniVIE's ``mpl_gen3_roc.xml``, not bundled with sshc). The hand is the 20-joint
kinematic MPL hand (radians, the paper's box-car servo, feedback noise sd 0.05 rad).

Run::

    python examples/mpl_roc_grasp.py --data /path/to/data --out out/mpl
    SSHC_DATA=/path/to/data python examples/mpl_roc_grasp.py --seconds 1

Writes ``OUT/mpl_roc_grasp.json`` (what the controller did) and ``OUT/mpl_roc_grasp.png``. Without
the ROC file it prints ``skipped: ...`` and exits 0.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from sshc import SSHController, default_params
from sshc.plants.hands import DEFAULT_NOISE_SD, mpl_hand
from sshc.scenarios import Scenario, simulate
from sshc.synergy.base import SynergyMap
from sshc.synergy.limited import JointLimitedSynergy
from sshc.synergy.roc import CombinedRocSynergy, read_roc_tables

ROC_FILE = "mpl_gen3_roc.xml"


def build_controller(g: SynergyMap) -> SSHController:
    """The one place the controller is made: the SSHC with the default tuning for this hand.

    The feedback noise variance is in the hand's units (rad^2), and the map is seen through the
    joint limits, so the estimator does not mistake a joint at its limit for an object.
    """
    return SSHController(default_params(g, feedback_variance=DEFAULT_NOISE_SD**2))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, default=os.environ.get("SSHC_DATA"), help="folder of ROC_FILE")
    parser.add_argument("--seconds", type=float, default=2.0, help="closing time at 0.5/s (2.0)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, default=Path("out/mpl_roc_grasp"))
    args = parser.parse_args(argv)
    roc = None if args.data is None else Path(args.data) / ROC_FILE
    if roc is None or not roc.is_file():
        print(f"skipped: no {ROC_FILE} (MiniVIE's MPL ROC tables); pass --data DIR or set SSHC_DATA")
        return 0

    # The map: Power Grasp and Tip Grasp superposed, seen through the MPL joint limits.
    tables = read_roc_tables(roc)
    raw = CombinedRocSynergy([tables["Power Grasp"], tables["Tip Grasp"]])
    g = JointLimitedSynergy(raw)
    plant = mpl_hand(raw)  # the plant is the raw hand; it clips at its own joint limits
    controller = build_controller(g)

    # Commands (T, 2): close Power Grasp at 0.5/s, hold 0.5 s, open at 0.5/s for as long again.
    dt, rate = 0.02, 0.5
    n_close, n_hold = round(args.seconds / dt), round(0.5 / dt)
    commands = np.zeros((2 * n_close + n_hold, 2))
    commands[:n_close, 0] = rate
    commands[n_close + n_hold :, 0] = -rate
    traj = simulate(controller, plant, Scenario("power", commands, np.zeros(2), dt=dt), seed=args.seed)

    p = traj.position
    summary = {
        "p1_peak": float(p[:, 0].max()),
        "p1_commanded_peak": float(min(rate * args.seconds, 1.0)),
        "p2_peak_abs": float(np.abs(p[:, 1]).max()),  # never commanded: should stay near 0
        "p1_final": float(p[-1, 0]),  # the hand reopened if this is near 0
        "steps": int(p.shape[0]),
    }
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "mpl_roc_grasp.json").write_text(json.dumps(summary, indent=2) + "\n")

    fig = Figure(figsize=(7.0, 2.6), layout="constrained")
    FigureCanvasAgg(fig)
    left, right = fig.subplots(1, 2)
    left.plot(traj.time, p[:, 0], label="p1 (Power)")
    left.plot(traj.time, p[:, 1], label="p2 (Tip)")
    left.set(xlabel="time (s)", ylabel="control position", title="SSHC position")
    left.legend(fontsize=7)
    for j in (1, 2, 3):  # the index finger's MCP, PIP, DIP
        left_line = right.plot(traj.time, traj.actual[:, j], label=g.joint_names[j])[0]
        right.plot(traj.time, traj.joint_command[:, j], ls="--", lw=0.7, color=left_line.get_color())
    right.set(xlabel="time (s)", ylabel="angle (rad)", title="index finger (dashed: command)")
    right.legend(fontsize=7)
    fig.savefig(args.out / "mpl_roc_grasp.png", dpi=150)
    print(json.dumps(summary))
    return 0


if __name__ == "__main__":
    sys.exit(main())
