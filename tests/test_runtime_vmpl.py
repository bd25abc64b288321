"""``sshc run`` against ``sshc vmpl-sim`` over loopback UDP: the grasp closes and opens as in process."""

from __future__ import annotations

import threading

import numpy as np
import pytest

from runtime_helpers import ROC, config, free_port
from sshc.cli.main import main
from sshc.runtime.config import build_controller, build_synergy
from sshc.runtime.plants import make_plant, mpl_grasp_task
from sshc.runtime.recording import read_recording
from sshc.runtime.replay import replay
from sshc.runtime.sources import grasp_open_profile
from sshc.runtime.vmpl_sim import VmplSimulator
from sshc.scenarios.hands import grasp_metrics
from sshc.scenarios.simulate import Scenario, Trajectory, simulate

MAP = "roc:Cylindrical Grasp"
NOISE = 0.05


def _in_process(seed: int) -> dict[str, float]:
    c = config(synergy__map=MAP)
    g = build_synergy(c)
    task = mpl_grasp_task(g)
    scenario = Scenario(
        "grasp-open", grasp_open_profile(1, 0.02), task.open_position.copy(), contact=task.contact
    )
    traj = simulate(build_controller(c, g), task.plant(noise_sd=NOISE), scenario, seed)
    return grasp_metrics(traj, task)


def test_run_against_vmpl_sim_grasps_and_opens_like_the_simulation(tmp_path) -> None:
    c = config(synergy__map=MAP)
    g = build_synergy(c)
    task = mpl_grasp_task(g)
    plant, first = make_plant(g, physics=False, obj="grasp", noise_sd=NOISE, seed=7, dt=0.02)
    percept_port = free_port()
    sim = VmplSimulator(
        plant,
        first,
        listen=("127.0.0.1", 0),
        send_to=("127.0.0.1", percept_port),
        lockstep=True,
        history=1000,
    )
    stop = threading.Event()
    worker = threading.Thread(target=sim.run, args=(stop,), daemon=True)
    worker.start()
    record = tmp_path / "session.csv"
    try:
        status = main(
            [
                "run",
                "--quiet",
                "--rate",
                "250",
                "--record",
                str(record),
                "--set",
                "controller.dt_s=0.02",
                "--set",
                f"synergy.map='{MAP}'",
                "--set",
                f"synergy.file='{ROC}'",
                "--set",
                f"link.command_to='127.0.0.1:{sim.address[1]}'",
                "--set",
                f"link.percepts_on='127.0.0.1:{percept_port}'",
            ]
        )
    finally:
        stop.set()
        worker.join(2.0)
        sim.close()
    assert status == 0
    rec = read_recording(record)
    assert rec.end is not None and rec.data.shape[0] == 375
    out, fb = rec.block("out"), rec.block("fb")
    assert np.all(np.isfinite(out))
    # every command arrived and was stepped (lockstep), plus the shutdown's repeats of the last posture
    assert sim.counts.accepted == 375 + 3 and sim.counts.n_dropped == 0 and sim.out_of_limits == 0
    actual = np.array([a for _, a in list(sim.history)[:375]])
    t = np.arange(375) * 0.02
    traj = Trajectory(t, rec.block("cmd"), out, actual, fb, rec.block("pos"))
    wire = grasp_metrics(traj, task)
    ref = [_in_process(seed) for seed in range(5)]
    for key in ("hold_mismatch", "contact_error", "free_closure"):
        values = np.array([r[key] for r in ref])
        scatter = max(4 * values.std(ddof=1), 0.1 * abs(values.mean()), 1e-3)
        assert abs(wire[key] - values.mean()) <= scatter, (key, wire[key], values)
    # the object stopped the hand: the stopped joints sit at the object, the free ones closed
    assert wire["contact_error"] < 0.01 and wire["free_closure"] > 0.3
    # and it opened again: the last feedback is back near the open posture
    q_open = g.joint_limits.clip(np.asarray(g(task.open_position)))
    closed_gap = np.abs(actual[240] - q_open).max()
    assert np.abs(actual[-1] - q_open).max() < 0.25 * closed_gap
    assert replay(rec).identical


@pytest.mark.parametrize("physics", [True])
def test_vmpl_sim_runs_the_mujoco_hand(physics: bool) -> None:
    pytest.importorskip("mujoco")
    c = config(synergy__map=MAP)
    g = build_synergy(c)
    plant, first = make_plant(g, physics=physics, obj="grasp", noise_sd=0.0, seed=0, dt=0.02)
    sim = VmplSimulator(plant, first, listen=("127.0.0.1", 0), send_to=("127.0.0.1", free_port()))
    try:
        q = np.zeros(27)
        q[7:] = g.joint_limits.clip(np.asarray(g(np.array([0.6]))))
        import socket

        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as tx:
            tx.sendto(q.astype("<f4").tobytes(), sim.address)
            import select

            select.select([sim.endpoint.fileno()], [], [], 1.0)
        sim.poll()
        for _ in range(50):
            sim.step()
        assert sim.counts.accepted == 1
        moved = np.abs(np.asarray(plant.actual) - first)
        assert moved.max() > 0.1
    finally:
        sim.close()
