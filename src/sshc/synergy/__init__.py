"""Synergy maps ``G: R^M -> R^N`` from a low-DoF control space to joint space."""

from sshc.synergy.base import Box, SynergyMap, forward_difference_jacobian
from sshc.synergy.linear import PAPER_FINGERS, PAPER_OPEN_HAND, LinearSynergy, paper_synergy

__all__ = [
    "PAPER_FINGERS",
    "PAPER_OPEN_HAND",
    "Box",
    "LinearSynergy",
    "SynergyMap",
    "forward_difference_jacobian",
    "paper_synergy",
]
