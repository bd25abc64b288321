"""The controller a user builds the natural way on the MPL hand closes, holds its other synergy
still and reopens (the trap of a map that leaves its joint limits, now handled by default)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from sshc import SSHController, default_params, mpl_hand
from sshc.synergy.roc import CombinedRocSynergy, read_roc_tables

ROC = Path(__file__).resolve().parents[2] / "shared" / "data" / "mpl_gen3_roc.xml"


def test_the_natural_mpl_controller_closes_holds_the_other_synergy_and_reopens() -> None:
    if not ROC.is_file():
        pytest.skip("shared data folder missing")
    tables = read_roc_tables(ROC)
    g = CombinedRocSynergy([tables["Power Grasp"], tables["Tip Grasp"]])
    ctl = SSHController(default_params(g, feedback_variance=0.05**2))  # the README's few lines
    hand = mpl_hand(g)
    feedback = hand.reset(seed=0)
    for _ in range(100):  # Power Grasp at 0.8/s for 2 s: past the closed end, into the limits
        feedback = hand.step(ctl.step(feedback, np.array([0.8, 0.0])))
    assert ctl.position[0] > 0.95, ctl.position  # it closes (the trap stalled it at 0.35)
    assert abs(ctl.position[1]) < 0.05, ctl.position  # the Tip coordinate stays (the trap: 0.31)
    for _ in range(150):  # open for 3 s
        feedback = hand.step(ctl.step(feedback, np.array([-0.8, 0.0])))
    assert ctl.position[0] < 0.05, ctl.position  # and it reopens (the trap: never)
