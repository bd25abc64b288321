"""What the controller keeps when a step's update fails: a skipped update, or the members'
previous estimates where the new ones are not finite. Pure functions of the step's states."""

from __future__ import annotations

import math

import numpy as np

from sshc.estimation.filter import finish_step
from sshc.estimation.kernels.base import Posterior
from sshc.estimation.layout import FilterState, expand
from sshc.estimation.plan import FilterPlan
from sshc.features.base import Step

__all__ = ["finite_or_kept", "skipped_update"]


def skipped_update(plan: FilterPlan, step: Step, previous: FilterState) -> FilterState:
    """An update that could not be factored: the prediction, its covariance inflated 5 %
    (``previous``, the state before the step, if the prediction itself failed)."""
    predicted = step.predicted
    size = previous.size
    if predicted is None:  # the prediction itself failed: keep the state, report the fault
        step.diagnostics["estimator_fault"] = np.ones(size, dtype=bool)
        return previous
    posterior = Posterior(predicted.prior.x.copy(), 1.05 * predicted.prior.P, np.zeros(size))
    step.diagnostics["update_skipped"] = np.ones(size, dtype=bool)
    return finish_step(plan, predicted, posterior)


def finite_or_kept(
    new: FilterState, previous: FilterState, step: Step | None, *, screened: bool
) -> FilterState:
    """``new``, with the members whose mean or covariance is not finite keeping ``previous``'s.

    Without fault handling (``screened`` False) or outside a step, a non-finite estimate raises
    ``ValueError`` instead (the controller then leaves its state as it was).
    """
    # A sum is finite only if every entry is (or, rarely, huge entries overflow: checked below).
    if math.isfinite(new.x.sum()) and math.isfinite(new.P.sum()):
        return new
    bad_x = ~np.isfinite(new.x).all(axis=1)
    bad_p = np.asarray(~np.isfinite(new.P).reshape(new.P.shape[0], -1).all(axis=1))
    bad: np.ndarray = bad_x | bad_p[new.group]
    if not bad.any():
        return new
    if not screened or step is None:
        raise ValueError("step: the inputs made the estimate non-finite; the state is left as it was")
    step.diagnostics["estimator_fault"] = bad
    new, old = expand(new), expand(previous)
    x = np.where(bad[:, None], old.x, new.x)
    p = np.where(bad[:, None, None], old.P, new.P)
    return new._replace(x=x, P=p)
