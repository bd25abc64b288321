"""Gymnasium environments of the plants (the optional ``gym`` extra: ``pip install 'sshc[gym]'``).

- :class:`~sshc.envs.hand.HandEnv`: action = joint command ``(N,)``, observation = joint feedback
  ``(N,)``, both boxes from the joint limits;
- :class:`~sshc.envs.control.ControlSpaceEnv`: action = velocity command ``(M,)`` through a
  controller inside, observation = joint feedback and the controller's position ``(N + M,)``.

Importing this package imports ``gymnasium``.
"""

from sshc.envs.control import ControlSpaceEnv, SynergyController
from sshc.envs.hand import DEFAULT_HORIZON, HandEnv, plant_joint_limits

__all__ = ["DEFAULT_HORIZON", "ControlSpaceEnv", "HandEnv", "SynergyController", "plant_joint_limits"]
