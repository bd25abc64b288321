"""The SSHC estimator: the model (F, Q, R), the plan, the one filter and its kernels, defaults.

:mod:`sshc.estimation.ekf` is the dense single-filter reference of Eq. 10-19;
:mod:`sshc.estimation.filter` the batched step every controller runs, over a
:mod:`~sshc.estimation.plan` and a :mod:`~sshc.estimation.layout`, on a kernel of
:mod:`sshc.estimation.kernels`.
"""

from sshc.estimation.defaults import default_params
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
from sshc.estimation.filter import filter_step
from sshc.estimation.layout import FilterState, initial_filter_state
from sshc.estimation.model import TRANSITIONS, SSHCParams, Transition, transition_matrix
from sshc.estimation.plan import FilterPlan, filter_plan

__all__ = [
    "TRANSITIONS",
    "FilterPlan",
    "FilterState",
    "GaussianState",
    "SSHCParams",
    "SSHCState",
    "Transition",
    "build_measurement",
    "condition_on",
    "default_params",
    "filter_plan",
    "filter_step",
    "initial_filter_state",
    "initial_state",
    "joint_command",
    "measurement_model",
    "output_position",
    "predict",
    "sshc_step",
    "transition_matrix",
    "update",
]
