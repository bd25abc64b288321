"""The contact oracle: the integrator before the contact, pinned to the contact after it."""

from __future__ import annotations

import numpy as np
import pytest

from sshc.controllers.integrator import IntegratorController
from sshc.scenarios.oracle import ContactOracle
from sshc.synergy.linear import paper_synergy


def test_oracle_integrates_until_the_contact_and_stops_there() -> None:
    g = paper_synergy()
    oracle = ContactOracle(g, np.zeros(2), np.array([1.0, 0.0]), 0.9)
    integrator = IntegratorController(g)
    oracle.reset(np.zeros(2))
    integrator.reset(np.zeros(2))
    command = np.array([0.5, -0.1])
    feedback = np.zeros(3)
    for _ in range(80):  # 1.6 s at 0.5/s: p1 reaches 0.8, before the contact
        np.testing.assert_allclose(oracle.step(feedback, command), integrator.step(feedback, command))
    for _ in range(100):
        out = oracle.step(feedback, command)
    np.testing.assert_allclose(oracle.position[0], 0.9)  # held at the contact, not the box edge
    np.testing.assert_allclose(out[1], 0.1)  # the paper's index finger on its object limit
    for _ in range(10):
        oracle.step(feedback, -command)
    assert oracle.position[0] == pytest.approx(0.9 - 10 * 0.02 * 0.5)  # reverses at once


def test_oracle_rejects_a_zero_path() -> None:
    with pytest.raises(ValueError, match="path_velocity"):
        ContactOracle(paper_synergy(), np.zeros(2), np.zeros(2), 0.5)
