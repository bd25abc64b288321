"""Innovations of a running controller: a monitor that records them, and a live window.

:class:`InnovationMonitor` wraps an :class:`~sshc.controllers.sshc.SSHController` (with any
features) and, after each step, reads the innovations of the update the controller made from
its last step (:func:`~sshc.diagnostics.innovations.step_innovations`). :class:`LiveNis` keeps
the trailing-window NIS of the feedback and command blocks and says whether the window is inside
its chi-square bounds: what a runtime reports while it runs.
"""

from __future__ import annotations

from collections import deque

import numpy as np
from numpy.typing import ArrayLike

from sshc._validate import FloatArray
from sshc.controllers.sshc import SSHController
from sshc.diagnostics.consistency import chi2_bounds
from sshc.diagnostics.innovations import InnovationRecord, StepInnovations, step_innovations

__all__ = ["InnovationMonitor", "LiveNis"]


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
        self._steps: deque[tuple[float, int, float, int]] = deque(maxlen=window)
        self._bounds: dict[int, tuple[float, float]] = {}

    def update(self, step: StepInnovations) -> None:
        """Add one step (member 0 of ``step``)."""
        self._steps.append(
            (
                float(step.nis_feedback[0]) if step.dof_feedback[0] else 0.0,
                int(step.dof_feedback[0]),
                float(step.nis_commands[0]) if step.dof_commands[0] else 0.0,
                int(step.dof_commands[0]),
            )
        )

    def _bound(self, dof: int) -> tuple[float, float]:
        if dof not in self._bounds:
            lo, hi = chi2_bounds(dof, self.alpha)
            self._bounds[dof] = (float(lo), float(hi))
        return self._bounds[dof]

    def block(self, which: str) -> tuple[float, int, str]:
        """``(window NIS, window dof, "ok" | "HIGH" | "LOW" | "-")`` of ``"feedback"`` or ``"commands"``."""
        col = {"feedback": 0, "commands": 2}[which]
        nis = float(sum(s[col] for s in self._steps))
        dof = int(sum(s[col + 1] for s in self._steps))
        if len(self._steps) < self.window or dof == 0:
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
        step = self.controller.batch.last_step
        b = self.controller.batch
        m = b.plan.n_meas
        if step is None or step.predicted is None or step.posterior is None or step.hold.any():
            zero = np.zeros(1, dtype=np.intp)
            innov = StepInnovations(
                np.full((1, m), np.nan), np.zeros(1), np.zeros(1), np.zeros(1), zero, zero, np.zeros(1)
            )
        else:
            fb = (
                step.feedback
                if step.feedback_used is None
                else np.where(step.feedback_used, step.feedback, 0.0)
            )
            innov = step_innovations(b.plan, step.predicted, fb, step.feedback_used, step.r_scale)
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
