"""Features of the SSHC controller: parts that compose with the one filter at fixed hooks.

Fault handling (:mod:`~sshc.features.faults`, with gating in :mod:`~sshc.features.gating`), the
stall and push restarts (:mod:`~sshc.features.stall` with its posteriors in
:mod:`~sshc.features.stall_tracks` and their runs of evidence in :mod:`~sshc.features.stall_runs`;
:mod:`~sshc.features.push` with its state in :mod:`~sshc.features.push_state`, its noise estimate in
:mod:`~sshc.features.push_noise` and its scan in :mod:`~sshc.features.push_scan`; both weighing the
evidence of :mod:`~sshc.features.evidence`), the rest model (:mod:`~sshc.features.rest`) and
adaptive process noise (:mod:`~sshc.features.adaptive`). :mod:`~sshc.features.base` says what a feature is.
"""

from sshc.features.adaptive import AdaptiveProcessNoise
from sshc.features.base import Feature, Step
from sshc.features.faults import FaultHandling
from sshc.features.gating import Gating
from sshc.features.push import PushRestart
from sshc.features.rest import RestHold
from sshc.features.stall import StallRestart

__all__ = [
    "AdaptiveProcessNoise",
    "FaultHandling",
    "Feature",
    "Gating",
    "PushRestart",
    "RestHold",
    "StallRestart",
    "Step",
]
