"""A physics-simulated grasp: the MPL-like MuJoCo hand closes on the slot object under the SSHC,
and the run is saved as a small GIF.

The control space is one coordinate made here (no data needed): p in [0, 1] flexes the four
fingers' MCP, PIP and DIP joints and brings the thumb in. Needs ``pip install 'sshc[mujoco]'``;
the GIF needs an OpenGL backend (``MUJOCO_GL=egl`` or ``osmesa``; without one the GIF is skipped
and said so).

Run::

    python examples/mujoco_grasp.py --seconds 1.5 --out out/mujoco

Writes ``OUT/mujoco_grasp.json`` (contacts, joint angles) and ``OUT/mujoco_grasp.gif``.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from sshc import LinearSynergy, SSHController, default_params
from sshc.scenarios import Scenario, simulate
from sshc.synergy.base import Box, SynergyMap
from sshc.synergy.mpl import MPL_HAND_JOINT_NAMES, mpl_hand_limits_box

#: Closing angle per unit of p, rad: (MCP, PIP, DIP) of each finger, then the thumb's 4 joints.
FINGER_CLOSE = (1.2, 1.1, 0.8)
THUMB_CLOSE = (0.6, 0.5, 0.4, 0.4)
#: A close view of the palm of the default MPL-like hand.
CAMERA = {"lookat": (0.02, 0.09, 0.33), "distance": 0.3, "azimuth": 300.0, "elevation": -25.0}


def closing_synergy() -> LinearSynergy:
    """One control coordinate p in [0, 1] from the open hand (all zeros) to a power grasp."""
    w = np.zeros((20, 1))
    for finger in range(4):
        w[4 * finger + 1 : 4 * finger + 4, 0] = FINGER_CLOSE
    w[16:20, 0] = THUMB_CLOSE
    limits = mpl_hand_limits_box()
    return LinearSynergy(limits.clip(np.zeros(20)), w, Box.uniform(1, 0.0, 1.0), limits, MPL_HAND_JOINT_NAMES)


def build_controller(g: SynergyMap, noise_sd: float) -> SSHController:
    """The one place the controller is made: the SSHC tuned for feedback noise ``noise_sd`` rad."""
    return SSHController(default_params(g, feedback_variance=noise_sd**2))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=1.5, help="closing at 0.6/s for this long (1.5)")
    parser.add_argument("--fps", type=float, default=10.0, help="GIF frames per simulated second (10)")
    parser.add_argument("--size", type=int, default=160, help="GIF width in pixels (160)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, default=Path("out/mujoco_grasp"))
    args = parser.parse_args(argv)
    try:
        from sshc.sim.mpl_model import slot_object
        from sshc.sim.plant import MujocoHand
        from sshc.sim.render import Renderer, save_gif, select_gl_backend
    except ImportError:
        print("skipped: MuJoCo is not installed (pip install 'sshc[mujoco]')")
        return 0

    noise_sd = 0.01
    g = closing_synergy()
    plant = MujocoHand(objects=[slot_object()], noise_sd=noise_sd)
    dt = plant.dt
    commands = np.full((round(args.seconds / dt), 1), 0.6)
    traj = simulate(
        build_controller(g, noise_sd), plant, Scenario("close", commands, np.zeros(1), dt=dt), seed=args.seed
    )

    args.out.mkdir(parents=True, exist_ok=True)
    summary: dict[str, object] = {
        "p_final": float(traj.position[-1, 0]),
        "contacts": {part: bool(touching) for part, touching in plant.contacts().items()},
        "index_mcp_command_minus_actual_rad": float(traj.joint_command[-1, 1] - traj.actual[-1, 1]),
        "gif": None,
    }
    backend = select_gl_backend()
    if backend is None:
        print("no OpenGL backend: GIF skipped (set MUJOCO_GL=egl or osmesa)")
    else:
        # Replay the recorded joint angles in a render-only copy of the scene.
        every = max(1, round(1.0 / (args.fps * dt)))
        qpos = np.array(plant.data.qpos)
        frames = []
        width = args.size
        with Renderer(plant.model, backend, width=width, height=width * 3 // 4, camera=CAMERA) as renderer:
            for q in traj.actual[::every]:
                qpos[[plant.model.joint(name).qposadr[0] for name in plant.joint_names]] = q
                frames.append(renderer.frame(qpos))
        save_gif(args.out / "mujoco_grasp.gif", frames, fps=args.fps)
        summary["gif"] = "mujoco_grasp.gif"
    (args.out / "mujoco_grasp.json").write_text(json.dumps(summary, indent=2) + "\n")
    print(json.dumps(summary))
    return 0


if __name__ == "__main__":
    sys.exit(main())
