"""Pinch-then-full-grasp of the slot object and the pull mechanism on the MPL-like hand."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from sshc.sim.scenarios import slot_synergy
from sshc.sim.tasks import CONTROLLERS, TaskConfig, run_named

mujoco = pytest.importorskip("mujoco")

DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data"
ROC = DATA / "mpl_gen3_roc.xml"
needs_data = pytest.mark.skipif(not ROC.is_file(), reason="shared data (mpl_gen3_roc.xml) not available")


@needs_data
def test_full_grasp_after_pinch_touches_with_three_fingers_and_sshc_lags_less() -> None:
    config = TaskConfig()
    g = slot_synergy(ROC)
    out = {name: run_named("pinch_full", name, g, config, seed=0)[1] for name in ("sshc", "integrator")}
    for name in ("sshc", "integrator"):
        for finger in ("index", "middle", "thumb"):
            assert out[name][f"full_hold_contact_{finger}"] > 0.9
        assert out[name]["full_hold_contact_palm"] == 0.0
    for finger in ("index", "middle"):
        assert out["sshc"][f"full_hold_mismatch_{finger}"] < out["integrator"][f"full_hold_mismatch_{finger}"]


@needs_data
def test_pull_pushes_a_loose_object_as_free_fall_upward_predicts() -> None:
    """With no finger on the cylinder, F - m g accelerates it: 0.5 (F/m - g) t^2 over the pull.

    The push starts at the first sample of the pull and the displacement is read at its last
    sample, so the pushed time is ``pull_s`` minus at most one control period either way.
    """
    config = TaskConfig(noise_sd=0.01, hold_s=0.2)
    _, met, _ = run_named("pull", "integrator", slot_synergy(ROC), config, seed=0)
    assert met["hold_contact_index"] == 0.0  # this placement is not grasped (see the report)
    accel = config.pull_force / 0.1 - 9.81
    lo = 0.5 * accel * (config.pull_s - config.dt) ** 2
    hi = 0.5 * accel * (config.pull_s + config.dt) ** 2
    assert lo <= met["pull_displacement"] <= hi


def test_controller_names() -> None:
    assert CONTROLLERS == ("sshc", "integrator", "inverse_feedback")
    with pytest.raises(ValueError, match="scenario"):
        run_named("nope", "sshc", None, TaskConfig(), 0)  # type: ignore[arg-type]
    assert np.isfinite(TaskConfig().pinch_full_commands()[0]).all()
