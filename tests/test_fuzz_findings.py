"""What a fuzzing pass found in the earlier controllers, each checked on the default controller."""

from __future__ import annotations

import numpy as np
import pytest

from sshc import FaultHandling, SSHController, default_params, paper_hand, paper_synergy
from sshc.features import Gating, PushRestart, StallRestart

PARAMS = default_params(paper_synergy(), feedback_variance=0.3)
OPEN = np.array([1.0, 1.0, -1.0])


@pytest.mark.parametrize(
    ("feedback", "command"),
    [
        (OPEN, np.array([1.7e308, 0.0])),
        (OPEN, np.array([-1e300, 0.0])),
        (np.array([1e308, 1.0, -1.0]), np.zeros(2)),
        (np.array([-1.7e308, 1e308, 1e308]), np.array([2.5e307, -2.5e307])),
    ],
)
def test_no_input_however_large_leaves_the_state_non_finite_or_moves_the_hand(
    feedback: np.ndarray, command: np.ndarray
) -> None:
    ctl = SSHController(PARAMS)
    reference = SSHController(PARAMS)
    for _ in range(20):
        ctl.step(OPEN, np.zeros(2))
        reference.step(OPEN, np.zeros(2))
    out = ctl.step(feedback, command)
    reference.step(OPEN, np.zeros(2))
    assert np.all(np.isfinite(out)) and np.all(np.isfinite(ctl.state.x)) and np.all(np.isfinite(ctl.state.P))
    # The hand stays where the user left it: within the noise of a run that never saw the input.
    for _ in range(50):
        out = ctl.step(OPEN, np.zeros(2))
        reference.step(OPEN, np.zeros(2))
        assert np.all(np.isfinite(out))
    np.testing.assert_allclose(ctl.position, reference.position, atol=0.05)


def test_the_filter_alone_refuses_what_would_make_its_state_non_finite() -> None:
    ctl = SSHController(PARAMS, features=())
    ctl.step(OPEN, np.zeros(2))
    before = ctl.state
    for command in (np.array([1.7e308, 1.7e308]), np.array([1e300, 0.0]), np.array([np.inf, 0.0])):
        with pytest.raises(ValueError, match="command: non-finite entries or magnitudes"):
            ctl.step(OPEN, command)
    assert np.array_equal(ctl.state.x, before.x) and np.array_equal(ctl.state.P, before.P)
    assert np.all(np.isfinite(ctl.step(OPEN, np.zeros(2))))


def _jump_after_outage(seconds: float, kind: str, seed: int) -> float:
    hand = paper_hand(noise_sd=float(np.sqrt(0.3)))
    feedback = hand.reset(seed=seed)
    ctl = SSHController(PARAMS)
    for _ in range(50):
        feedback = hand.step(ctl.step(feedback, np.array([0.5, 0.0])))
    for _ in range(100):
        feedback = hand.step(ctl.step(feedback, np.zeros(2)))
    for _ in range(round(seconds / PARAMS.dt)):
        if kind == "dead":
            feedback = hand.step(ctl.step(np.full(3, np.nan), np.zeros(2)))
        else:  # the decoder is silent: the watchdog holds the hand
            feedback = hand.step(ctl.step(feedback, None))
    before = ctl.position.copy()
    worst = 0.0
    for _ in range(5):  # 100 ms after the input comes back
        feedback = hand.step(ctl.step(feedback, np.zeros(2)))
        worst = max(worst, float(np.max(np.abs(ctl.position - before))))
    return worst


@pytest.mark.parametrize("kind", ["dead", "watchdog"])
def test_reacquisition_after_a_long_outage_is_as_smooth_as_after_a_short_one(kind: str) -> None:
    """The covariance stays bounded while no feedback is used, so the first samples after a minute
    without feedback move the hand no more than after a second (the noise of a few samples)."""
    short = max(_jump_after_outage(1.0, kind, seed) for seed in range(3))
    long = max(_jump_after_outage(60.0, kind, seed) for seed in range(3))
    assert long < 0.1, f"jump after 60 s: {long:.3f}"
    assert long < 2.0 * short + 0.02


def _push_restarts(corrupt: str, seed: int) -> float:
    hand = paper_hand(noise_sd=float(np.sqrt(0.3)))
    feedback = hand.reset(seed=seed)
    ctl = SSHController(PARAMS)
    rng = np.random.default_rng(seed + 100)
    for _ in range(50):
        feedback = hand.step(ctl.step(feedback, np.array([0.5, 0.0])))
    for _ in range(50):
        feedback = hand.step(ctl.step(feedback, np.zeros(2)))
    frozen = feedback.copy()
    held = feedback.copy()
    start = ctl.summary()["push_restarts"]
    for _ in range(1000):  # 20 s of rest, nobody pushes
        read = feedback.copy()
        if corrupt == "dropouts":  # 30 % of the readings held at their last value
            read = np.where(rng.random(3) < 0.3, held, read)
        elif corrupt == "one stuck":
            read[1] = frozen[1]
        elif corrupt == "two stuck":
            read[1:] = frozen[1:]
        held = read
        feedback = hand.step(ctl.step(read, np.zeros(2)))
    return ctl.summary()["push_restarts"] - start


@pytest.mark.slow
def test_held_and_stuck_readings_do_not_make_the_push_test_fire() -> None:
    """Held or stuck readings repeat bit for bit: they are left out of the noise estimate, which
    no longer collapses (before: 25, 36 and 96 restarts in 20 s against 2.6 clean)."""
    seeds = range(4)
    clean = np.mean([_push_restarts("clean", s) for s in seeds])
    for corrupt in ("dropouts", "one stuck", "two stuck"):
        count = np.mean([_push_restarts(corrupt, s) for s in seeds])
        assert count <= max(3.0 * clean, 6.0), f"{corrupt}: {count} restarts in 20 s (clean {clean})"


@pytest.mark.parametrize(
    ("build", "message"),
    [
        (lambda: SSHController(PARAMS, initial_variance=float("nan")), "initial_variance"),
        (lambda: SSHController(PARAMS, initial_variance=-1.0), "initial_variance"),
        (lambda: FaultHandling(watchdog_s="0.1"), "watchdog_s"),  # type: ignore[arg-type]
        (lambda: FaultHandling(max_command=True), "max_command"),  # type: ignore[arg-type]
        (lambda: FaultHandling(stuck_samples=1), "stuck_samples"),
        (lambda: Gating(joint_threshold=complex(4, 1)), "joint_threshold"),  # type: ignore[arg-type]
        (lambda: PushRestart(threshold="12"), "threshold"),  # type: ignore[arg-type]
        (lambda: StallRestart(grid_step=float("nan")), "grid_step"),
        (lambda: SSHController(PARAMS, features=(object(),)), "features"),  # type: ignore[arg-type]
        (lambda: SSHController(PARAMS, features=(PushRestart(), PushRestart())), "twice"),
    ],
)
def test_every_argument_is_checked_when_the_controller_is_built(build: object, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        build()  # type: ignore[operator]


@pytest.mark.parametrize("bad", [np.array([1.0 + 1j, 1.0, -1.0]), "1,1,-1", np.zeros(4), np.zeros((3, 1))])
def test_complex_text_and_misshapen_inputs_are_refused_with_the_state_unchanged(bad: object) -> None:
    ctl = SSHController(PARAMS)
    ctl.step(OPEN, np.zeros(2))
    x = ctl.state.x.copy()
    with pytest.raises(ValueError, match="feedback"):
        ctl.step(bad, np.zeros(2))  # type: ignore[arg-type]
    assert np.array_equal(ctl.state.x, x)
