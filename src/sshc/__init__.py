"""sshc: the State-Space Hand Controller (SSHC) and the tools around it.

Conventions, once for the whole package
---------------------------------------
- Symbols follow the paper "State-Space Control of Prosthetic Hand Shape": ``M`` control
  dimensions, ``N`` joints, ``G`` the synergy map, ``d_f`` / ``d_c`` the feedback and control
  delays in samples, ``dt`` the sample interval. Equation numbers in comments are the paper's.
- Vectors are 1-D float64 arrays (``(n,)``, never ``(n, 1)`` columns); sequences are time-major
  ``(T, dim)``; batches go on a leading axis ``(B, ...)``.
- Randomness is explicit: simulators take ``seed=`` (an int or a ``numpy.random.Generator``);
  the same seed gives the same run bit for bit.
- Core maths are pure functions over immutable parameters and states
  (:mod:`sshc.estimation`); controllers are thin stateful shells around them.
"""

from sshc.controllers.integrator import IntegratorController
from sshc.controllers.inverse_feedback import InverseFeedbackController
from sshc.controllers.sshc import BatchedSSHC, SSHController, default_features
from sshc.estimation.defaults import default_params
from sshc.estimation.model import SSHCParams
from sshc.features import AdaptiveProcessNoise, FaultHandling, Gating, PushRestart, RestHold, StallRestart
from sshc.features.sets import rest_features
from sshc.plants.hands import human20_hand, mpl_hand
from sshc.plants.kinematic import KinematicHand, paper_hand
from sshc.synergy.base import Box, SynergyMap
from sshc.synergy.files import load_synergy
from sshc.synergy.limited import JointLimitedSynergy
from sshc.synergy.linear import LinearSynergy, paper_synergy

__all__ = [
    "AdaptiveProcessNoise",
    "BatchedSSHC",
    "Box",
    "FaultHandling",
    "Gating",
    "IntegratorController",
    "InverseFeedbackController",
    "JointLimitedSynergy",
    "KinematicHand",
    "LinearSynergy",
    "PushRestart",
    "RestHold",
    "SSHCParams",
    "SSHController",
    "StallRestart",
    "SynergyMap",
    "default_features",
    "default_params",
    "human20_hand",
    "load_synergy",
    "mpl_hand",
    "paper_hand",
    "paper_synergy",
    "rest_features",
]

__version__ = "0.1.0"
