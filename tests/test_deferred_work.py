"""The controller's deferred work (the stall evidence waiting to be added) done early gives the
same bits as done when a step needs it; the runtime does it in its idle time."""

from __future__ import annotations

import numpy as np
import pytest

from sshc import SSHController, default_params, paper_synergy
from sshc.runtime.idle import IdleSettler
from sshc.synergy.builtin import builtin_roc_synergy
from sshc.synergy.limited import JointLimitedSynergy


def _grasp_stream(m: int, n_steps: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Commands that close, hold against a stop, reverse and rest, per coordinate."""
    rng = np.random.default_rng(seed)
    t = np.arange(n_steps)
    cmd = np.stack([0.8 * np.sign(np.sin(2 * np.pi * t / (70 + 23 * i))) for i in range(m)], axis=1)
    cmd[(t // 90) % 4 == 3] = 0.0
    return cmd, rng.standard_normal((n_steps, 1))


def _run(params, cmd, noise, sd, stop, settle_at):
    """Outputs, the stall posteriors and the summary; the hand stops at ``stop`` in control space."""
    ctl = SSHController(params)
    g = params.synergy
    box = g.control_box
    p = box.clip(np.zeros(g.n_controls))
    out, waiting = [], []
    for k in range(cmd.shape[0]):
        p = np.minimum(box.clip(p + params.dt * cmd[k]), stop)
        fb = g(p) + sd * noise[k, 0] * np.linspace(-1.0, 1.0, g.n_joints)
        out.append(ctl.step(fb, cmd[k]))
        waiting.append(ctl.deferred_work())
        if k in settle_at:
            ctl.settle()
            assert ctl.deferred_work() == 0
    tracks = ctl.feature_state("stall_restart").tracks
    return np.array(out), tracks.log_likelihood, ctl.summary(), waiting


@pytest.mark.parametrize("hand", ["paper", "roc"])
def test_settling_early_changes_no_number(hand: str) -> None:
    if hand == "paper":
        params = default_params(paper_synergy(), feedback_variance=0.3)
        sd, stop = 0.3, np.array([0.4, 0.6])
    else:
        params = default_params(JointLimitedSynergy(builtin_roc_synergy()), feedback_variance=0.02**2)
        sd, stop = 0.01, np.array([0.55, 0.7])
    m = params.n_controls
    cmd, noise = _grasp_stream(m, 900, seed=3)
    rng = np.random.default_rng(5)
    early = set(rng.choice(900, size=120, replace=False).tolist())
    every = set(range(900))
    base = _run(params, cmd, noise, sd, stop, set())
    assert max(base[3]) > 0  # evidence did wait
    for settle_at in (early, every):
        got = _run(params, cmd, noise, sd, stop, settle_at)
        assert np.array_equal(got[0], base[0])
        for a, b in zip(got[1], base[1], strict=True):
            assert np.array_equal(a, b)
        assert got[2] == base[2]
    assert base[2]["stall_restarts"] > 0  # the posteriors were used


class _Deferring:
    """A controller double that defers ``work`` samples and records when it settles."""

    def __init__(self, work: int) -> None:
        self.work, self.settled = work, 0

    def deferred_work(self) -> int:
        return self.work

    def settle(self) -> None:
        self.work, self.settled = 0, self.settled + 1


def test_the_idle_settler_settles_only_with_enough_waiting_and_time() -> None:
    import time

    few = _Deferring(3)
    IdleSettler(few, minimum=4).run(time.perf_counter() + 1.0)
    assert few.settled == 0
    ctl = _Deferring(8)
    settler = IdleSettler(ctl, minimum=4)
    settler.run(time.perf_counter() + 1.0)
    assert ctl.settled == 1 and settler.settles == 1 and settler.estimate >= 0.0
    ctl.work = 8
    settler.estimate = 10.0  # a settle that would not fit before the deadline
    settler.run(time.perf_counter() + 1.0)
    assert ctl.settled == 1 and settler.postponed == 1
    while settler.estimate > 0.5:  # a stale estimate shrinks while settles are postponed
        settler.run(time.perf_counter() + 0.5)
    settler.run(time.perf_counter() + 0.5)
    assert ctl.settled == 2 and settler.postponed > 1
    assert IdleSettler.attach(object()) is None
    with pytest.raises(ValueError, match="minimum"):
        IdleSettler(ctl, minimum=0)
