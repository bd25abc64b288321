"""Why the `off` scenario cannot tell controllers apart on the kinematic hands (docs/results.md):
every controller commands a posture on the manifold, and a push along the manifold's normal does not
move any controller's position, so the released joints land on the manifold whatever the controller."""

from __future__ import annotations

import numpy as np
import pytest

from sshc import paper_hand, paper_synergy
from sshc.scenarios import paper, simulate
from sshc.scenarios.pushes import manifold_normal
from sshc.scenarios.reproduce import CONTROLLERS, ReproduceConfig, make_controllers


@pytest.mark.parametrize("name", CONTROLLERS)
def test_the_off_push_leaves_every_controller_where_it_was_and_the_hand_on_the_manifold(name: str) -> None:
    g = paper_synergy()
    normal = manifold_normal(g, paper.HALF_CLOSED)
    jac = g.jacobian(paper.HALF_CLOSED)
    assert jac is not None
    np.testing.assert_allclose(np.linalg.pinv(jac) @ normal, 0.0, atol=1e-12)  # no component along G
    controller = make_controllers(ReproduceConfig(noise_sd=1e-3))[name]
    traj = simulate(controller, paper_hand(noise_sd=0.0), paper.off(g), seed=0)
    pushed = (traj.time >= 1.0) & (traj.time < 2.0)
    released = traj.time >= 2.0
    # Held off the manifold during the push ...
    assert np.abs((traj.actual[pushed] - g(paper.HALF_CLOSED)) @ normal).max() > 0.2
    # ... yet the controller's position did not move, and the hand is back on the manifold at once.
    assert np.abs(traj.position[pushed] - traj.position[pushed][0]).max() < 1e-9
    assert np.abs((traj.actual[released] - g(paper.HALF_CLOSED)) @ normal).max() < 1e-9
