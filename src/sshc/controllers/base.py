"""The controller contract shared by the SSHC and the baselines.

A controller turns the joint feedback ``p'_f[k]`` (N,) and the user's command velocity
``v_c[k]`` (M,) into a joint command ``p'_c[k]`` (N,) once per sample.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np
from numpy.typing import ArrayLike

from sshc._validate import FloatArray, as_vector
from sshc.synergy.base import SynergyMap

__all__ = ["Controller", "checked_inputs"]


@runtime_checkable
class Controller(Protocol):
    """What every controller offers: a name, its synergy map, ``reset`` and ``step``."""

    name: str
    synergy: SynergyMap

    def reset(self, position: ArrayLike | None = None) -> None:
        """Start again at rest at control-space ``position`` (M,); the box's clip of 0 if None."""
        ...

    def step(self, feedback: ArrayLike, command: ArrayLike) -> FloatArray:
        """Consume ``p'_f[k]`` (N,) and ``v_c[k]`` (M,); return ``p'_c[k]`` (N,)."""
        ...

    @property
    def position(self) -> FloatArray:
        """The control-space position (M,) behind the last joint command."""
        ...


def checked_inputs(
    synergy: SynergyMap, feedback: ArrayLike, command: ArrayLike
) -> tuple[FloatArray, FloatArray]:
    """Validate one step's inputs: finite vectors of lengths N and M."""
    return (
        as_vector("feedback", feedback, synergy.n_joints),
        as_vector("command", command, synergy.n_controls),
    )


def start_position(synergy: SynergyMap, position: ArrayLike | None) -> FloatArray:
    """The reset position: as given (checked), or the control box's nearest point to 0."""
    if position is None:
        return synergy.control_box.clip(np.zeros(synergy.n_controls))
    return synergy.check_position(position, "position")
