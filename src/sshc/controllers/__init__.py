"""Controllers: the SSHC's real-time shell and the paper's two baselines."""

from sshc.controllers.base import Controller
from sshc.controllers.integrator import IntegratorController
from sshc.controllers.inverse_feedback import InverseFeedbackController
from sshc.controllers.sshc import SSHController

__all__ = ["Controller", "IntegratorController", "InverseFeedbackController", "SSHController"]
