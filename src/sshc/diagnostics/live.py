"""Innovations of a running controller: a monitor that records them, and a live window.

:func:`last_innovations` reads the innovations of the update a controller made in its last step
(:func:`~sshc.diagnostics.innovations.step_innovations` on the controller's own prediction).
:class:`InnovationMonitor` wraps an :class:`~sshc.controllers.sshc.SSHController` (with any
features) and records them step by step. :class:`LiveNis` keeps the trailing-window NIS of the
feedback and command blocks and says whether the window is inside its chi-square bounds;
:class:`NisTracker` is what the runtime runs after each tick: the step's NIS and degrees of
freedom per block, the window's flags, and the count of windows outside (:data:`NIS_COLUMNS`).
"""

from __future__ import annotations

import math
from collections import deque
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from sshc._validate import FloatArray
from sshc.controllers.sshc import SSHController
from sshc.diagnostics.consistency import chi2_bounds
from sshc.diagnostics.innovations import InnovationRecord, StepInnovations, step_innovations

__all__ = ["NIS_COLUMNS", "InnovationMonitor", "LiveNis", "NisTracker", "last_innovations"]

#: What :meth:`NisTracker.observe` returns per step: each block's NIS and degrees of freedom, and
#: each block's window flag (+1 above its upper bound, -1 below its lower one, 0 inside, NaN
#: while the window is not full or has no degrees of freedom).
NIS_COLUMNS: tuple[str, ...] = ("nis_fb", "dof_fb", "nis_cmd", "dof_cmd", "nis_fb_flag", "nis_cmd_flag")
_FLAGS = {"HIGH": 1.0, "LOW": -1.0, "ok": 0.0, "-": math.nan}


def last_innovations(controller: Any, *, totals: bool = True) -> StepInnovations | None:
    """The innovations of member 0's update in ``controller``'s last step.

    ``totals=False``: the per-block NIS only (see
    :func:`~sshc.diagnostics.innovations.step_innovations`). A step that made no update (no step
    yet, a held output, a failed prediction) has no rows (zero NIS and degrees of freedom). None
    if ``controller`` does not expose its last step (``controller.batch.last_step``).
    """
    b = getattr(controller, "batch", None)
    if b is None or not hasattr(b, "last_step"):
        return None
    step = b.last_step
    if step is None or step.predicted is None or step.posterior is None or step.hold.any():
        zero = np.zeros(1, dtype=np.intp)
        return StepInnovations(
            np.full((1, b.plan.n_meas), np.nan),
            np.zeros(1),
            np.zeros(1),
            np.zeros(1),
            zero,
            zero,
            np.zeros(1),
        )
    # The update's own feedback NIS, where it computed one on these rows: no second solve.
    known = None if totals or not getattr(step, "nis_computed", False) else step.posterior.feedback_nis
    fb = step.feedback
    if known is None and step.feedback_used is not None:
        fb = np.where(step.feedback_used, fb, 0.0)
    return step_innovations(
        b.plan, step.predicted, fb, step.feedback_used, step.r_scale, totals=totals, feedback_nis=known
    )


class LiveNis:
    """Trailing-window NIS of the feedback and command blocks, updated one step at a time.

    ``update(step)`` takes a :class:`StepInnovations` of one member; :attr:`status` is a short
    text such as ``"nis f 0.98 c 1.02 ok"`` (window NIS over its dof; ``HIGH``/``LOW`` outside).
    """

    def __init__(self, window: int = 25, alpha: float = 0.05) -> None:
        if isinstance(window, bool) or not isinstance(window, int) or window < 1:
            raise ValueError(f"window: must be an integer >= 1, got {window!r}")
        chi2_bounds(1, alpha)  # checks alpha
        self.window, self.alpha = window, alpha
        # per column: feedback NIS, feedback dof, command NIS, command dof
        self._columns: tuple[deque[float], ...] = tuple(deque(maxlen=window) for _ in range(4))
        self._bounds: dict[int, tuple[float, float]] = {}

    def update(self, step: StepInnovations) -> None:
        """Add one step (member 0 of ``step``)."""
        dof_f, dof_c = int(step.dof_feedback[0]), int(step.dof_commands[0])
        values = (
            float(step.nis_feedback[0]) if dof_f else 0.0,
            dof_f,
            float(step.nis_commands[0]) if dof_c else 0.0,
            dof_c,
        )
        for column, value in zip(self._columns, values, strict=True):
            column.append(value)

    def _bound(self, dof: int) -> tuple[float, float]:
        if dof not in self._bounds:
            lo, hi = chi2_bounds(dof, self.alpha)
            self._bounds[dof] = (float(lo), float(hi))
        return self._bounds[dof]

    def block(self, which: str) -> tuple[float, int, str]:
        """``(window NIS, window dof, "ok" | "HIGH" | "LOW" | "-")`` of ``"feedback"`` or ``"commands"``."""
        col = {"feedback": 0, "commands": 2}[which]
        nis = float(sum(self._columns[col]))
        dof = int(sum(self._columns[col + 1]))
        if len(self._columns[col]) < self.window or dof == 0:
            return nis, dof, "-"
        lo, hi = self._bound(dof)
        return nis, dof, "HIGH" if nis > hi else "LOW" if nis < lo else "ok"

    @property
    def status(self) -> str:
        parts = []
        for name, tag in (("feedback", "f"), ("commands", "c")):
            nis, dof, flag = self.block(name)
            ratio = nis / dof if dof else float("nan")
            parts.append(f"{tag} {ratio:.2f} {flag}")
        return "nis " + " ".join(parts)


class InnovationMonitor:
    """An :class:`SSHController` that records the innovations of each of its updates.

    It is a controller (``synergy``, ``reset``, ``step``, ``position``), so it runs wherever the
    controller does (e.g. :func:`~sshc.scenarios.simulate.simulate`); :meth:`record` returns what
    it saw (``keep=False`` keeps nothing but the live window: for a long runtime session). A
    step whose controller skipped the update (a held output) records no rows. With ``live`` the
    runtime's status line reports the window (:func:`sshc.runtime.loop.status_line`).
    """

    name = "sshc"

    def __init__(self, controller: SSHController, *, live: LiveNis | None = None, keep: bool = True) -> None:
        if not isinstance(controller, SSHController):
            raise ValueError(f"controller: expected an SSHController, got {type(controller).__name__}")
        if not controller.features:
            raise ValueError(
                "controller: a controller without features takes the fused step; "
                "use filter_innovations for the filter alone"
            )
        self.controller = controller
        self.synergy = controller.synergy
        self.live = live
        self.keep = keep
        self._steps: list[StepInnovations] = []

    @property
    def position(self) -> FloatArray:
        return self.controller.position

    def reset(self, position: ArrayLike | None = None) -> None:
        self.controller.reset(position)
        self._steps = []

    def step(self, feedback: ArrayLike | None, command: ArrayLike | None) -> FloatArray:
        out = self.controller.step(feedback, command)
        innov = last_innovations(self.controller)
        assert innov is not None  # an SSHController says what its last step did
        if self.keep:
            self._steps.append(innov)
        if self.live is not None:
            self.live.update(innov)
        return out

    def summary(self) -> dict[str, float]:
        """The controller's summary."""
        return self.controller.summary()

    def record(self) -> InnovationRecord:
        """The innovations of the steps since the last reset, time-major, one member."""
        s = self._steps
        if not s:
            raise ValueError("record: no steps kept (keep=False, or no step since the reset)")
        return InnovationRecord(
            np.stack([x.standardised for x in s]),
            np.stack([x.nis_feedback for x in s]),
            np.stack([x.nis_commands for x in s]),
            np.stack([x.nis for x in s]),
            np.stack([x.dof_feedback for x in s]),
            np.stack([x.dof_commands for x in s]),
            np.stack([x.log_det for x in s]),
        )


class NisTracker:
    """The innovation diagnostics of a running controller, one step at a time (the runtime's).

    After each controller step, :meth:`observe` reads its innovations (:func:`last_innovations`),
    adds them to the live window (:attr:`live`, a :class:`LiveNis`) and returns the values of
    :data:`NIS_COLUMNS`; :meth:`summary` counts the full windows of each block and those above and
    below their bounds. :meth:`attach` gives None for a controller that does not expose its last
    step. Deterministic: the same steps give the same values, bit for bit (a replay's).
    """

    columns = NIS_COLUMNS

    def __init__(self, controller: Any, *, window: int = 25, alpha: float = 0.05) -> None:
        self.controller = controller
        self.live = LiveNis(window, alpha)
        self._counts = {"feedback": [0, 0, 0], "commands": [0, 0, 0]}  # windows, above, below

    @classmethod
    def attach(cls, controller: Any, *, window: int = 25, alpha: float = 0.05) -> NisTracker | None:
        """A tracker of ``controller``, or None if it does not say what its last step did."""
        b = getattr(controller, "batch", None)
        if b is None or not hasattr(b, "last_step") or not hasattr(b, "plan"):
            return None
        return cls(controller, window=window, alpha=alpha)

    def observe(self) -> list[float]:
        """The last step's values of :data:`NIS_COLUMNS` (NaN everywhere if it cannot be read)."""
        innov = last_innovations(self.controller, totals=False)
        if innov is None:
            return [math.nan] * len(NIS_COLUMNS)
        self.live.update(innov)
        values = [
            float(innov.nis_feedback[0]),
            float(innov.dof_feedback[0]),
            float(innov.nis_commands[0]),
            float(innov.dof_commands[0]),
        ]
        for name in ("feedback", "commands"):
            flag = _FLAGS[self.live.block(name)[2]]
            values.append(flag)
            if not math.isnan(flag):
                counts = self._counts[name]
                counts[0] += 1
                counts[1] += flag > 0
                counts[2] += flag < 0
        return values

    def summary(self) -> dict[str, Any]:
        """``window``, ``alpha`` and per block its full ``windows``, ``above``, ``below`` and
        ``fraction_outside``."""
        out: dict[str, Any] = {"window": self.live.window, "alpha": self.live.alpha}
        for name, (n, above, below) in self._counts.items():
            out[name] = {
                "windows": n,
                "above": above,
                "below": below,
                "fraction_outside": (above + below) / n if n else math.nan,
            }
        return out
