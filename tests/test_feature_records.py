"""The features' record copies: ``replacer`` and ``replaced`` give what ``_replace`` gives."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import pytest

from sshc import SSHController, default_params, paper_synergy
from sshc.controllers.sshc import BatchedSSHC
from sshc.features.base import replaced, replacer


class _Record(NamedTuple):
    a: int
    b: float
    c: str
    d: tuple[int, ...]
    e: object = None


@pytest.mark.parametrize(
    "names", [("a",), ("e",), ("c", "a"), ("a", "e"), ("d", "b", "e"), ("e", "d", "c", "b", "a")]
)
def test_replacer_equals_replace(names: tuple[str, ...]) -> None:
    record = _Record(1, 2.0, "x", (3,), None)
    values = [f"new {name}" for name in names]
    out = replacer(_Record, *names)(record, *values)
    expected = record._replace(**dict(zip(names, values, strict=True)))
    assert type(out) is _Record
    assert out == expected
    assert replaced(record, **dict(zip(names, values, strict=True))) == expected
    assert record == _Record(1, 2.0, "x", (3,), None)  # the original is left as it was


@pytest.mark.parametrize("names", [(), ("z",), ("a", "a")])
def test_replacer_refuses_unknown_or_repeated_fields(names: tuple[str, ...]) -> None:
    with pytest.raises(ValueError, match="names: expected distinct fields of _Record"):
        replacer(_Record, *names)


def test_one_members_screen_keeps_the_reading_it_accepted_as_a_batch_does() -> None:
    """One member keeps its last accepted reading as Python floats (``last_row``); a batch keeps
    arrays. Both reject the same one-sample spike and give the same outputs (batched equals
    looped to 1e-12)."""
    params = default_params(paper_synergy(), feedback_variance=0.01)
    one, batch = SSHController(params), BatchedSSHC(params, 2)
    rng = np.random.default_rng(4)
    for k in range(300):
        feedback = 0.2 + rng.normal(0.0, 0.1, 3)
        if k == 150:
            feedback[1] += 5.0  # a one-sample spike: the jump test rejects it
        command = np.array([0.3, -0.2]) if k % 100 < 50 else np.zeros(2)
        out_one = one.step(feedback, command)
        out_batch = batch.step(np.stack([feedback, feedback]), np.stack([command, command]))
        np.testing.assert_allclose(out_batch, np.stack([out_one, out_one]), rtol=0.0, atol=1e-12)
    state = one.feature_state("fault_handling")
    assert state.last_accepted is None and len(state.last_row) == 3
    assert one.summary()["jumps_rejected"] == 1.0
    assert batch.summary()["jumps_rejected"] == 2.0
