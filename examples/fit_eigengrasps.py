"""Fit eigengrasps (PCA) to hand postures, save them in GraspIt!'s format, read them back and drive
the 20-joint human hand with them.

Postures come from the MPL ROC tables when ``--data`` (or ``SSHC_DATA``) holds
``mpl_gen3_roc.xml``; otherwise from a synthetic set made here: two hidden "synergies" of the
20-DoF human hand (flex all fingers; oppose the thumb) plus small independent noise, so the fit
should find about two dominant directions.

Run::

    python examples/fit_eigengrasps.py --out out/fit
    python examples/fit_eigengrasps.py --data /path/to/data --dims 3 --out out/fit

Writes ``OUT/eigengrasps.xml`` and ``OUT/fit_eigengrasps.json``.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

import numpy as np

from sshc import IntegratorController
from sshc.plants.hands import synergy_hand
from sshc.scenarios import Scenario, simulate
from sshc.synergy.base import SynergyMap
from sshc.synergy.eigengrasp import (
    eigengrasp_synergy,
    human_hand_limits_box,
    read_eigengrasps,
    write_eigengrasps,
)
from sshc.synergy.fit import fit_pca, sample_roc_postures
from sshc.synergy.roc import read_roc_tables


def synthetic_postures(n: int, rng: np.random.Generator) -> np.ndarray:
    """``n`` postures ``(n, 20)`` of the human hand from two hidden synergies plus noise, rad."""
    limits = human_hand_limits_box()
    mid = 0.5 * (limits.lower + limits.upper)
    flex = np.zeros(20)
    flex[[1, 2, 3, 5, 6, 7, 9, 10, 11, 13, 14, 15]] = 0.6  # MCP, PIP, DIP of the four fingers
    oppose = np.zeros(20)
    oppose[16:20] = (0.5, -0.4, 0.5, 0.5)  # the thumb's four joints
    amplitudes = rng.uniform(-1.0, 1.0, size=(n, 2))
    q = mid + amplitudes @ np.stack([flex, oppose]) + rng.normal(0.0, 0.02, size=(n, 20))
    return np.clip(q, limits.lower, limits.upper)


def build_controller(g: SynergyMap) -> IntegratorController:
    """The one place the controller is made (the integrator: this example is about the map)."""
    return IntegratorController(g)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, default=os.environ.get("SSHC_DATA"))
    parser.add_argument("--dims", type=int, default=2, help="eigengrasps to keep (2)")
    parser.add_argument("--postures", type=int, default=400, help="synthetic postures (400)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, default=Path("out/fit_eigengrasps"))
    args = parser.parse_args(argv)
    rng = np.random.default_rng(args.seed)

    roc = None if args.data is None else Path(args.data) / "mpl_gen3_roc.xml"
    if roc is not None and roc.is_file():
        source = "MPL ROC tables"
        postures = sample_roc_postures(read_roc_tables(roc), 30, rng)
        limits = None  # MPL joints: the plant below is the human hand, so it is skipped
    else:
        source = "synthetic"
        postures = synthetic_postures(args.postures, rng)
        limits = human_hand_limits_box()

    # Fit, write in GraspIt!'s eigengrasp XML, read back: the file is the map.
    fit = fit_pca(postures, args.dims)
    args.out.mkdir(parents=True, exist_ok=True)
    xml = args.out / "eigengrasps.xml"
    write_eigengrasps(fit.to_eigengrasps(), xml)
    eigen = read_eigengrasps(xml)
    rmse = float(np.sqrt(np.mean((fit.decode(fit.encode(postures)) - postures) ** 2)))
    summary: dict[str, object] = {
        "source": source,
        "postures": int(postures.shape[0]),
        "dims": args.dims,
        "explained_variance_ratio": [float(r) for r in fit.explained_variance_ratio],
        "reconstruction_rmse_rad": rmse,
        "read_back_eigengrasps": eigen.n_grasps,
    }

    if limits is not None:
        # Drive the human hand along eigengrasp 1 for 1 s with the map read from the file.
        g = eigengrasp_synergy(eigen, args.dims, limits)
        plant = synergy_hand(g, limits)
        commands = np.zeros((50, args.dims))
        commands[:, 0] = 0.5
        traj = simulate(
            build_controller(g),
            plant,
            Scenario("eigengrasp_1", commands, g.control_box.clip(np.zeros(args.dims))),
            seed=args.seed,
        )
        summary["p1_after_1s"] = float(traj.position[-1, 0])
        summary["hand_moved_rad"] = float(np.abs(traj.actual[-1] - traj.actual[0]).max())

    (args.out / "fit_eigengrasps.json").write_text(json.dumps(summary, indent=2) + "\n")
    print(json.dumps(summary))
    return 0


if __name__ == "__main__":
    sys.exit(main())
