"""Plants: simulated hands behind the plant contract."""

from sshc.plants.contract import Plant, check_plant
from sshc.plants.kinematic import KinematicHand, paper_hand

__all__ = ["KinematicHand", "Plant", "check_plant", "paper_hand"]
