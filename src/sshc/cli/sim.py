"""``sshc sim``: grasp scenarios on a physics-simulated hand (MuJoCo), with figures and snapshots.

``sshc sim --hand mpl|shadow --scenario NAME|all [--controller sshc|integrator|inverse_feedback]
[--out DIR] [--video]`` runs the scenarios (every controller unless one is named) and writes
``DIR/metrics.json`` (``{"config": ..., "scenarios": {SCENARIO: {CONTROLLER: {METRIC: value}}}}``),
``DIR/SCENARIO_CONTROLLER_joints.png`` (joint trajectories, contact periods shaded) and PNG
snapshots at key moments ``DIR/SCENARIO_CONTROLLER_MOMENT.png``; ``--video`` adds
``DIR/SCENARIO_CONTROLLER.gif``. Snapshots need an OpenGL backend (``MUJOCO_GL=egl`` or
``osmesa`` headless; chosen automatically and reported); without one they are skipped with a
message. The MPL-like hand reads its ROC tables from ``--roc`` (default
``DATA/mpl_gen3_roc.xml``; ``DATA`` is ``--data``, else ``$SSHC_DATA``, else ``../shared/data``)
and uses the project's built-in MPL space (``--roc builtin``) when no file is found; the Shadow
hand needs ``pip install 'sshc[shadow]'``. All five scenarios for the three controllers simulate
about 60 s of hand time and take about a minute on a 2-core machine with ``--no-render``
(``--time-scale 0.3``: about 15 s); snapshots add a few seconds per run, ``--video`` more.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import Any

from sshc.cli.arguments import GLOSSARY_EPILOG, add_config_argument, add_study_arguments, positive_float
from sshc.cli.data import add_data_arguments, resolve_synergy_file
from sshc.cli.progress import add_quiet_argument, progress_bar

__all__ = ["MOMENTS", "add_parser", "key_moments"]

_PROG = "sshc sim"
_SCENARIOS = ("pinch_full", "pull", "push_along", "push_off", "release")
_CONTROLLERS = ("sshc", "integrator", "inverse_feedback")

#: Key moments per scenario: (label, phase, which end of it).
MOMENTS: dict[str, tuple[tuple[str, str, str], ...]] = {
    "pinch_full": (("pinch", "pinch_hold", "end"), ("full", "full_hold", "end")),
    "pull": (("hold", "hold", "end"), ("pulled", "pull", "end")),
    "push_along": (("pushed", "push", "end"), ("after", "after", "end")),
    "push_off": (("pushed", "push", "end"), ("after", "after", "end")),
    "release": (("hold", "hold", "end"), ("open", "open", "end")),
}


def key_moments(scenario: str, phases: dict[str, tuple[int, int]]) -> list[tuple[str, int]]:
    """(label, sample index) of the snapshots of ``scenario``; always starts with ``start``."""
    out = [("start", 0)]
    for label, phase, end in MOMENTS.get(scenario, ()):
        a, b = phases[phase]
        out.append((label, (b - 1) if end == "end" else a))
    return out


def _camera(hand: str, plant: Any) -> dict[str, Any]:
    if hand == "mpl":
        return {"lookat": (0.02, 0.09, 0.33), "distance": 0.3, "azimuth": 300.0, "elevation": -25.0}
    centre = plant.palm_world[:3, 3] + plant.palm_direction((0.0, -0.04, 0.1))
    return {"lookat": tuple(centre), "distance": 0.3, "azimuth": 60.0, "elevation": -30.0}


def _run(args: argparse.Namespace) -> int:
    from sshc.cli.output import OutputSet
    from sshc.cli.tables import format_metrics_table
    from sshc.sim.experiments import run_all
    from sshc.sim.setups import SimConfig

    out: Path = args.out
    scenarios = _SCENARIOS if args.scenario == "all" else (args.scenario,)
    controllers = _CONTROLLERS if args.controller is None else (args.controller,)
    try:
        import mujoco  # noqa: F401
    except ImportError:
        print(f"{_PROG}: needs MuJoCo: pip install 'sshc[mujoco]'", file=sys.stderr)
        return 2
    if args.hand == "mpl":
        hand = _mpl_hand(args)
    else:
        from sshc.sim.shadow import shadow_available, shadow_setup

        if not shadow_available():
            raise ValueError("the Shadow hand's model files are missing: pip install 'sshc[shadow]'")
        hand = shadow_setup(args.dims)
    if args.config is not None:
        args.config.check_applies("sshc sim", ("filter.q_p_scale",))
    tuning = {} if args.config is None else {"q_p_scale": args.config.filter.q_p_scale}
    config = SimConfig(seed=args.seed, noise_sd=args.noise_sd, time_scale=args.time_scale, **tuning)
    with OutputSet(out, "sim") as outputs:
        start = time.perf_counter()
        with progress_bar("sim", args.quiet) as progress:
            metrics, runs = run_all(hand, config, scenarios, controllers, keep_runs=True, progress=progress)
        elapsed = time.perf_counter() - start
        simulated = sum(float(r.time[-1]) for r in runs.values())
        rtf = simulated / elapsed if elapsed > 0 else float("inf")
        metrics["config"]["real_time_factor"] = rtf
        from sshc.plotting.sim import joint_trajectory_figure

        joint_names = hand.synergy.joint_names
        outputs.path("metrics.json")
        for (scenario, ctrl), run in runs.items():
            figure = joint_trajectory_figure(run, hand.finger_joints, joint_names)
            outputs.save_figure(f"{scenario}_{ctrl}_joints.png", figure, dpi=120)
        metrics["config"]["gl_backend"] = _pictures(args, hand, runs, outputs)
        outputs.write_json("metrics.json", metrics)
        written = outputs.commit()
    print(format_metrics_table(metrics["scenarios"]))
    print(
        f"simulated {simulated:.1f} s in {elapsed:.1f} s: {rtf:.1f} x real time (closed loop, figures aside)"
    )
    print(f"wrote {len(written)} files to {out}")
    return 0


def _mpl_hand(args: argparse.Namespace) -> Any:
    """The MPL-like hand on the ROC file found for it, or on the built-in space."""
    from sshc.sim.setups import mpl_setup

    return mpl_setup(resolve_synergy_file(args, "mpl", _PROG))


def _pictures(
    args: argparse.Namespace, hand: Any, runs: dict[tuple[str, str], Any], outputs: Any
) -> str | None:
    """Snapshots (and with ``--video`` a GIF) of every run into ``outputs``; returns the GL backend."""
    if args.no_render:
        return None
    from sshc.cli.output import save_rgb_gif, save_rgb_png
    from sshc.sim.render import Renderer, select_gl_backend

    backend = select_gl_backend()
    if backend is None:
        print(
            f"{_PROG}: no OpenGL backend (MUJOCO_GL=egl or osmesa) works here: no snapshots", file=sys.stderr
        )
        return None
    print(f"rendering with MUJOCO_GL={backend}")
    config_objects = {"pinch_full": "slot", "release": "slot", "pull": "cylinder"}
    for (scenario, ctrl), run in runs.items():
        objects = (hand.objects[config_objects[scenario]],) if scenario in config_objects else ()
        plant = hand.make_plant(objects, noise_sd=0.0, feedback_delay=1, dt=0.02)
        moments = key_moments(scenario, run.phases)
        step = max(1, round(0.04 / float(run.time[1] - run.time[0])))
        frames_at = list(range(0, run.qpos.shape[0], step)) if args.video else []
        total = len(moments) + len(frames_at)
        label = f"{scenario}/{ctrl}"
        with (
            Renderer(plant.model, backend, camera=_camera(hand.name, plant)) as r,
            progress_bar(f"render {label}", args.quiet) as progress,
        ):
            done = 0
            for name, k in moments:
                save_rgb_png(outputs.path(f"{scenario}_{ctrl}_{name}.png"), r.frame(run.qpos[k]))
                done += 1
                progress(done, total, name)
            frames = []
            for k in frames_at:
                frames.append(r.frame(run.qpos[k]))
                done += 1
                progress(done, total, "video")
            if frames:
                save_rgb_gif(outputs.path(f"{scenario}_{ctrl}.gif"), frames, fps=25.0)
    return backend


def add_parser(subparsers: Any) -> None:
    """Register ``sshc sim``."""
    parser = subparsers.add_parser(
        "sim",
        help="grasp scenarios on a MuJoCo hand (MPL-like or Shadow): metrics, figures, snapshots",
        description=__doc__,
        epilog=GLOSSARY_EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--hand", choices=("mpl", "shadow"), required=True)
    parser.add_argument("--scenario", choices=(*_SCENARIOS, "all"), default="all", help="(all)")
    parser.add_argument("--controller", choices=_CONTROLLERS, help="one controller (default: all three)")
    parser.add_argument("--video", action="store_true", help="also write an animated GIF per run")
    parser.add_argument("--no-render", action="store_true", help="no snapshots (metrics and figures only)")
    add_data_arguments(parser, file_option="--roc")
    parser.add_argument("--dims", type=int, choices=(2, 3), default=3, help="Shadow control dimensions (3)")
    add_study_arguments(
        parser,
        out="sshc-sim",
        trials=None,
        noise_sd=0.05,
        noise_help="feedback noise (0.05)",
        noise_metavar="RAD",
    )
    parser.add_argument(
        "--time-scale", type=positive_float, default=1.0, metavar="X", help="stretch every phase by X (1)"
    )
    add_quiet_argument(parser)
    add_config_argument(parser, "the SSHC's q_p_scale; a file that sets anything else is refused")
    parser.set_defaults(func=_run)
