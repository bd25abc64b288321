"""One SSHC rebuilt with other features: a push test's threshold changed, the rest model or the
displacement test at rest in place of the other.

Each function returns a new :class:`~sshc.controllers.sshc.SSHController` with the same filter
(parameters, kernel, initial variance) and leaves its argument as it was, so a study can sweep a
knob of the controller a command runs without rebuilding it from its settings.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

from sshc.controllers.sshc import SSHController
from sshc.features.base import Feature
from sshc.features.push import PushRestart
from sshc.features.rest import RestHold
from sshc.features.sets import push_features, rest_features

__all__ = ["PUSH_TESTS", "with_features", "with_push_restart", "with_rest_model", "with_threshold"]

#: Features whose push test has a ``threshold`` (the rest model's, the displacement test's).
PUSH_TESTS = ("push_restart", "rest_hold")


def with_features(controller: SSHController, features: Sequence[Feature]) -> SSHController:
    """``controller``'s filter (parameters, kernel, initial variance) with ``features``."""
    return SSHController(
        controller.params,
        features=features,
        kernel=controller.batch.kernel,
        initial_variance=controller.initial_variance,
    )


def with_threshold(controller: SSHController, threshold: float) -> SSHController:
    """``controller`` with every push test (a feature named in :data:`PUSH_TESTS` that has a
    ``threshold``) set to ``threshold``; ValueError if it has none."""
    features = list(controller.features)
    changed = False
    for i, feature in enumerate(features):
        if feature.name in PUSH_TESTS and dataclasses.is_dataclass(feature) and hasattr(feature, "threshold"):
            features[i] = dataclasses.replace(feature, threshold=float(threshold))
            changed = True
    if not changed:
        raise ValueError(
            f"controller: has no push test with a threshold (features {list(controller.feature_names)})"
        )
    return with_features(controller, features)


def with_rest_model(controller: SSHController, rest: RestHold | None = None) -> SSHController:
    """``controller``'s filter with :func:`~sshc.features.sets.rest_features` (the default
    features, with the rest model ``rest`` or its defaults)."""
    return with_features(controller, rest_features(rest))


def with_push_restart(controller: SSHController, push: PushRestart | None = None) -> SSHController:
    """``controller``'s filter with :func:`~sshc.features.sets.push_features` (the displacement
    test at rest, ``push`` or its defaults, in place of the rest model)."""
    return with_features(controller, push_features(push))
