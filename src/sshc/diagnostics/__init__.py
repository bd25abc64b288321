"""Consistency diagnostics of the SSHC filter and fitting its noise to data.

- :mod:`~sshc.diagnostics.innovations`: the innovations and their covariance, per step and block;
- :mod:`~sshc.diagnostics.consistency`: windowed chi-square bounds on the NIS, whiteness;
- :mod:`~sshc.diagnostics.noise_likelihood`: the noise's log-likelihood over four log-factors;
- :mod:`~sshc.diagnostics.fitting`: maximum-likelihood noise with standard errors;
- :mod:`~sshc.diagnostics.simulate`: sessions drawn from the SSHC's own model.
"""

from sshc.diagnostics.consistency import NisConsistency, Whiteness, chi2_bounds, nis_consistency, whiteness
from sshc.diagnostics.fitting import NOISE_NAMES, NoiseFit, fit_noise, noise_log_likelihood, scaled_noise
from sshc.diagnostics.innovations import (
    InnovationRecord,
    StepInnovations,
    filter_innovations,
    step_innovations,
)
from sshc.diagnostics.simulate import SimulatedSession, simulate_model

__all__ = [
    "NOISE_NAMES",
    "InnovationRecord",
    "NisConsistency",
    "NoiseFit",
    "SimulatedSession",
    "StepInnovations",
    "Whiteness",
    "chi2_bounds",
    "filter_innovations",
    "fit_noise",
    "nis_consistency",
    "noise_log_likelihood",
    "scaled_noise",
    "simulate_model",
    "step_innovations",
    "whiteness",
]
