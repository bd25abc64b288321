"""Sets of features: the canonical order, the project's default, and a plain description of them."""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from typing import Any

from sshc.features.adaptive import AdaptiveProcessNoise
from sshc.features.base import Feature
from sshc.features.faults import FaultHandling
from sshc.features.push import PushRestart
from sshc.features.rest import RestHold
from sshc.features.stall import StallRestart

__all__ = [
    "check_feature_switches",
    "default_features",
    "describe_features",
    "feature_set",
    "push_features",
    "rest_features",
]


def feature_set(
    *,
    faults: bool | FaultHandling = True,
    stall: bool | StallRestart = True,
    push: bool | PushRestart = False,
    adaptive: bool | AdaptiveProcessNoise = False,
    rest: bool | RestHold = True,
) -> tuple[Feature, ...]:
    """Features in their canonical order: each ``True`` (default settings), a settings object, or
    ``False`` (left out). With no arguments: the project's default (:func:`default_features`)."""
    out: list[Feature] = []
    kinds = ((faults, FaultHandling), (stall, StallRestart), (push, PushRestart), (rest, RestHold))
    for value, kind in kinds:
        if value is True:
            out.append(kind())
        elif value is not False:
            if not isinstance(value, kind):
                raise ValueError(f"expected True, False or {kind.__name__}, got {value!r}")
            out.append(value)
    if adaptive is True:
        out.append(AdaptiveProcessNoise())
    elif adaptive is not False:
        if not isinstance(adaptive, AdaptiveProcessNoise):
            raise ValueError(f"adaptive: expected True, False or AdaptiveProcessNoise, got {adaptive!r}")
        out.append(adaptive)
    return tuple(out)


def describe_features(features: Sequence[Feature]) -> dict[str, dict[str, Any]]:
    """The features' names and settings as plain data (for the outputs that say what ran)."""
    out: dict[str, dict[str, Any]] = {}
    for feature in features:
        is_settings = dataclasses.is_dataclass(feature) and not isinstance(feature, type)
        settings: dict[str, Any] = dataclasses.asdict(feature) if is_settings else {}  # type: ignore[call-overload]
        out[feature.name] = settings
    return out


def default_features() -> tuple[Feature, ...]:
    """The project's controller: fault handling, the stall restart and the rest model (a resting
    hand holds where it was left and yields only to the rest model's push test)."""
    return feature_set()


def rest_features(rest: RestHold | None = None) -> tuple[Feature, ...]:
    """The default features with the rest model ``rest`` (:mod:`sshc.features.rest`; its defaults
    if None: then :func:`default_features`)."""
    return feature_set(push=False, rest=rest or RestHold())


def push_features(push: PushRestart | None = None) -> tuple[Feature, ...]:
    """The default features with the displacement test at rest (:mod:`sshc.features.push`, ``push``
    or its defaults) in place of the rest model: the estimate keeps the filter's ``Q_p`` at rest
    and restarts where the test finds the hand moved. It keeps more of a short push at the paper's
    noise, and wanders (docs/long-sessions.md); the default until the rest model."""
    return feature_set(push=push or PushRestart(), rest=False)


def check_feature_switches(config: object) -> None:
    """Check a study config's ``fault_handling``, ``stall_restart``, ``push_restart`` and
    ``rest_hold`` fields: each True, False or that feature's settings (what :func:`feature_set`
    takes)."""
    for name, kind in (
        ("fault_handling", FaultHandling),
        ("stall_restart", StallRestart),
        ("push_restart", PushRestart),
        ("rest_hold", RestHold),
    ):
        value = getattr(config, name)
        if not isinstance(value, (bool, kind)):
            raise ValueError(f"{name}: must be True, False or {kind.__name__} settings, got {value!r}")
