"""The control-space variant: action = velocity command in synergy space, a controller inside.

:class:`ControlSpaceEnv` runs a controller (the SSHC, the integrator, any object with
``reset(position=None)``, ``step(feedback (N,), command (M,)) -> joint command (N,)``,
``position`` (M,) and ``synergy``) between the agent and the plant, as a user drives a prosthesis:

- ``action_space``: a ``Box`` of shape ``(M,)``, ``[-max_speed, max_speed]`` per control
  dimension; one action is one velocity command ``v_c[k]`` (control units per second);
- ``observation_space``: a ``Box`` of shape ``(N + M,)``: the joint feedback (as in
  :class:`~sshc.envs.hand.HandEnv`) followed by the controller's position ``p`` clipped to the
  map's control box;
- reward, termination and truncation as in :class:`~sshc.envs.hand.HandEnv`.
"""

from __future__ import annotations

from typing import Any, Protocol

import numpy as np
from gymnasium import spaces
from numpy.typing import ArrayLike

from sshc._validate import FloatArray, as_positive, as_vector
from sshc.envs.hand import DEFAULT_HORIZON, HandEnv
from sshc.plants.contract import Plant
from sshc.synergy.base import Box, SynergyMap

__all__ = ["ControlSpaceEnv", "SynergyController"]


class SynergyController(Protocol):
    """What :class:`ControlSpaceEnv` needs of a controller."""

    synergy: SynergyMap

    def reset(self, position: ArrayLike | None = None) -> None:
        """Start again at ``position`` ``(M,)`` (default the controller's own start)."""
        ...

    def step(self, feedback: ArrayLike, command: ArrayLike) -> FloatArray:
        """One sample: feedback ``(N,)`` and velocity command ``(M,)`` in, joint command ``(N,)`` out."""
        ...

    @property
    def position(self) -> FloatArray:
        """The controller's control-space position now, shape ``(M,)``."""
        ...


class ControlSpaceEnv(HandEnv):
    """A plant driven through a controller by velocity commands (see the module docstring).

    Parameters
    ----------
    plant : Plant
        The hand, with ``N`` joints.
    controller : SynergyController
        Its ``synergy`` must output the plant's ``N`` joints.
    max_speed : float
        Bound of the action box per control dimension, control units per second.
    target, horizon, joint_limits, obs_margin
        As in :class:`~sshc.envs.hand.HandEnv`.
    """

    def __init__(
        self,
        plant: Plant,
        controller: SynergyController,
        *,
        max_speed: float = 1.0,
        target: ArrayLike | None = None,
        horizon: int = DEFAULT_HORIZON,
        joint_limits: Box | None = None,
        obs_margin: float | None = None,
    ) -> None:
        super().__init__(
            plant, target=target, horizon=horizon, joint_limits=joint_limits, obs_margin=obs_margin
        )
        g = controller.synergy
        if g.n_joints != self.n_joints:
            raise ValueError(f"controller: its map has N={g.n_joints} joints, the plant has {self.n_joints}")
        self.controller = controller
        self.control_box = g.control_box
        self.n_controls = int(g.n_controls)
        speed = as_positive("max_speed", max_speed)
        self.action_space = spaces.Box(-speed, speed, shape=(self.n_controls,), dtype=np.float64)
        low = np.concatenate([self._lower_obs, self.control_box.lower])
        high = np.concatenate([self._upper_obs, self.control_box.upper])
        self.observation_space = spaces.Box(low, high, dtype=np.float64)
        self._feedback: FloatArray = np.zeros(self.n_joints)

    _option_keys = ("posture", "target", "position")

    def _start(self, options: dict[str, Any]) -> None:
        """Restart the controller at ``options["position"]`` ``(M,)`` if given."""
        position = options.get("position")
        if position is not None:
            position = as_vector("options['position']", position, self.n_controls)
        self.controller.reset(position)

    def _joint_command(self, action: ArrayLike) -> FloatArray:
        """One controller step: the last feedback and the velocity command ``(M,)`` in."""
        command = as_vector("action", action, self.n_controls)
        return np.asarray(self.controller.step(self._feedback, command), dtype=np.float64)

    def _observation(self, feedback: FloatArray) -> FloatArray:
        """Feedback ``(N,)`` then the controller's position ``(M,)``, shape ``(N + M,)``."""
        self._feedback = np.asarray(feedback, dtype=np.float64)
        position = self.control_box.clip(np.asarray(self.controller.position, dtype=np.float64))
        return np.concatenate([self._observe(feedback), position])
