"""The controller's deferred work, done in the loop's idle time when it fits before the deadline.

A controller may put work off (the stall restart gathers its evidence and adds it to the
posteriors in runs, :mod:`sshc.features.stall_tracks`); it says how much is waiting
(``deferred_work()``) and does it on request (``settle()``), with the same numbers whenever it is
done. :class:`IdleSettler` asks for it after the joint command is sent, once enough is waiting
and only if the time it took before (a running estimate) still fits before the next deadline;
otherwise the step does it when it must, as without a loop.
"""

from __future__ import annotations

import time
from typing import Any

__all__ = ["IDLE_SETTLE_MIN", "IdleSettler"]

#: Waiting samples before the idle time settles them (the step itself settles at 32,
#: :data:`sshc.features.stall_tracks.PENDING`): early enough that the step rarely has to.
IDLE_SETTLE_MIN = 8
#: Weight of the newest duration in the running estimate of what a settle costs.
_NEWEST = 0.25
#: A settle that took longer than this times the estimate counts as this much (one preempted
#: settle does not hold the estimate up for long).
_CLIP = 2.0
#: Each postponement shrinks the estimate by this factor, so that a stale high estimate (a settle
#: the machine interrupted) is tried again after a few ticks.
_DECAY = 0.97


class IdleSettler:
    """Settle a controller's deferred work in idle time (see the module docstring).

    Parameters
    ----------
    controller : object
        Has ``deferred_work() -> int`` and ``settle() -> None``.
    minimum : int
        Waiting samples before a settle is tried.
    """

    def __init__(self, controller: Any, minimum: int = IDLE_SETTLE_MIN) -> None:
        if isinstance(minimum, bool) or not isinstance(minimum, int) or minimum < 1:
            raise ValueError(f"minimum: must be an integer >= 1, got {minimum!r}")
        self._deferred = controller.deferred_work
        self._settle = controller.settle
        self.minimum = minimum
        #: Running estimate of one settle's duration, s (0 until one has run).
        self.estimate = 0.0
        self.settles = 0
        self.postponed = 0

    @classmethod
    def attach(cls, controller: Any) -> IdleSettler | None:
        """A settler for ``controller``, or None if it defers nothing."""
        names = ("deferred_work", "settle")
        return cls(controller) if all(callable(getattr(controller, n, None)) for n in names) else None

    def run(self, until: float) -> None:
        """Settle if enough is waiting and the last settles' duration fits before ``until``
        (a ``time.perf_counter`` time)."""
        if self._deferred() < self.minimum:
            return
        start = time.perf_counter()
        if start + self.estimate > until:
            self.postponed += 1
            self.estimate *= _DECAY
            return
        self._settle()
        took = time.perf_counter() - start
        if self.settles == 0:
            self.estimate = took
        else:
            self.estimate += _NEWEST * (min(took, _CLIP * self.estimate) - self.estimate)
        self.settles += 1

    def summary(self) -> dict[str, float]:
        """Settles done in idle time, settles postponed for lack of time, the running estimate (s)."""
        return {"settles": self.settles, "postponed": self.postponed, "estimate_s": self.estimate}
