"""The SSHC estimator: model (F, Q, R), pure EKF functions, and defaults."""

from sshc.estimation.adaptive import AdaptiveProcessNoise
from sshc.estimation.ekf import (
    GaussianState,
    SSHCState,
    build_measurement,
    condition_on,
    initial_state,
    joint_command,
    measurement_model,
    output_position,
    predict,
    sshc_step,
    update,
)
from sshc.estimation.model import TRANSITIONS, SSHCParams, Transition, transition_matrix

__all__ = [
    "TRANSITIONS",
    "AdaptiveProcessNoise",
    "GaussianState",
    "SSHCParams",
    "SSHCState",
    "Transition",
    "build_measurement",
    "condition_on",
    "initial_state",
    "joint_command",
    "measurement_model",
    "output_position",
    "predict",
    "sshc_step",
    "transition_matrix",
    "update",
]
