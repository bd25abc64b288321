"""The controller's step (sshc.controllers.stepping): outputs kept from the step before are the
outputs formed again."""

from __future__ import annotations

import numpy as np

from sshc.controllers.sshc import SSHController
from sshc.controllers.stepping import feature_step
from sshc.estimation.defaults import default_params
from sshc.features.sets import rest_features
from sshc.synergy.linear import paper_synergy


def test_outputs_kept_from_a_held_rest_are_those_formed_again() -> None:
    # A quiet rest under the rest model leaves the means as the array they were: the step keeps
    # the outputs it formed from them. Stepped from the same states without them, every output
    # is the same bits, and the caller's arrays are its own.
    ctl = SSHController(default_params(paper_synergy(), feedback_variance=0.05), features=rest_features())
    batch = ctl.batch
    rng = np.random.default_rng(3)
    rest = ctl.state.x[0, :2].copy()
    posture = paper_synergy()(rest)
    kept = 0
    for k in range(400):
        command = np.zeros(2)
        pushed = np.array([0.3, 0.3, 0.0]) if 200 <= k < 260 else 0.0  # the hand moved a while
        feedback = (posture + pushed + rng.normal(0.0, 0.05, 3))[None]
        before = (batch._state, list(batch._feature_states), batch._formed)
        step, _, out = feature_step(batch._stages, before[0], before[1], feedback, command[None], before[2])
        fresh, _, _ = feature_step(batch._stages, before[0], before[1], feedback, command[None], None)
        assert np.array_equal(step.joint_command, fresh.joint_command)
        assert np.array_equal(step.position, fresh.position)
        assert np.array_equal(step.state.x, fresh.state.x)
        if out is not None and out is before[2]:
            kept += 1
            assert step.joint_command is not out.joint_command  # a copy: the caller may write it
        q = ctl.step(feedback[0], command)
        assert np.array_equal(q, step.joint_command[0])
        q[:] = np.nan  # written by the caller: the next outputs are unchanged by it
    assert kept > 100 and ctl.summary()["push_restarts"] >= 1
    assert np.isfinite(ctl.step(posture, np.zeros(2))).all()
