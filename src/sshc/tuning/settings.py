"""Controller settings as sweep axes: a dotted name of the configuration file, applied to a config.

An axis is named as its key in the controller configuration file (:mod:`sshc.config`):
``filter.q_p_scale``, ``push_restart.threshold``, ``fault_handling.gating.joint_threshold``,
``push_restart.enabled``. :func:`apply_settings` sets such values on a
:class:`~sshc.config.ControllerConfig`; :func:`canonical_settings` is the config as a canonical
JSON-able dict, which the cell keys hash.
"""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Iterable
from typing import Any

from sshc.config import ControllerConfig
from sshc.features.adaptive import AdaptiveProcessNoise
from sshc.features.faults import FaultHandling
from sshc.features.gating import Gating
from sshc.features.push import PushRestart
from sshc.features.rest import RestHold
from sshc.features.stall import StallRestart

__all__ = ["apply_settings", "canonical_settings", "check_axis_name", "setting_default"]

#: Tables that hold a feature (switched by ``.enabled``), and the class of each one's settings.
_FEATURES: dict[str, type] = {
    "fault_handling": FaultHandling,
    "stall_restart": StallRestart,
    "push_restart": PushRestart,
    "rest_hold": RestHold,
    "adaptive_noise": AdaptiveProcessNoise,
    "gating": Gating,
}


def _resolve(
    config: ControllerConfig, parts: list[str], name: str, enabling: bool = False
) -> tuple[list[Any], Any]:
    """The objects along ``parts[:-1]`` (features off taken at their defaults) and the default value."""
    classes = _FEATURES
    chain: list[Any] = [config]
    for part in parts[:-1]:
        holder = chain[-1]
        if not dataclasses.is_dataclass(holder) or part not in {f.name for f in dataclasses.fields(holder)}:
            raise ValueError(f"{name}: unknown setting (no table [{part}] here)")
        value = getattr(holder, part)
        if value is None:
            if not (enabling or parts[-1] == "enabled"):
                raise ValueError(
                    f"{name}: [{part}] is off in the base configuration (switch it on with {part}.enabled)"
                )
            value = classes[part]()
        if not dataclasses.is_dataclass(value):
            raise ValueError(f"{name}: {part} is a value, not a table")
        chain.append(value)
    leaf = parts[-1]
    holder = chain[-1]
    if leaf == "enabled":
        if len(chain) < 2 or parts[-2] not in _FEATURES:
            raise ValueError(f"{name}: only a feature table has 'enabled'")
        return chain, True
    fields = {f.name for f in dataclasses.fields(holder)}
    if leaf not in fields or dataclasses.is_dataclass(getattr(holder, leaf)):
        raise ValueError(f"{name}: unknown setting; known in this table: {sorted(fields)}")
    return chain, getattr(holder, leaf)


def check_axis_name(name: str) -> None:
    """A one-line error unless ``name`` is a setting of the controller configuration file."""
    parts = name.split(".")
    if len(parts) < 2 or not all(parts):
        raise ValueError(f"{name}: expected TABLE.KEY, e.g. filter.q_p_scale or push_restart.enabled")
    _resolve(ControllerConfig(), parts, name, enabling=True)


def setting_default(name: str, config: ControllerConfig | None = None) -> Any:
    """The value of setting ``name`` in ``config`` (the defaults when not given)."""
    check_axis_name(name)
    config = config or ControllerConfig()
    parts = name.split(".")
    if parts[-1] == "enabled":  # on if every table on the way is
        obj: Any = config
        for part in parts[:-1]:
            obj = None if obj is None else getattr(obj, part)
        return obj is not None
    return _resolve(config, parts, name, enabling=True)[1]


def _typed(name: str, default: Any, value: Any) -> Any:
    if isinstance(default, bool) or (default is None and isinstance(value, bool)):
        if not isinstance(value, bool):
            raise ValueError(f"{name}: expected true or false, got {value!r}")
        return value
    if isinstance(default, str):
        if not isinstance(value, str):
            raise ValueError(f"{name}: expected a string, got {value!r}")
        return value
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ValueError(f"{name}: expected a number, got {value!r}")
    if isinstance(default, int) or default is None:
        if float(value) != round(float(value)):
            raise ValueError(f"{name}: expected a whole number, got {value!r}")
        return round(float(value))
    return float(value)


def _set(config: ControllerConfig, name: str, value: Any) -> ControllerConfig:
    parts = name.split(".")
    check_axis_name(name)
    chain, default = _resolve(config, parts, name)
    value = _typed(name, default, value)
    if parts[-1] == "enabled":
        new = chain[-1] if value else None
    else:
        try:
            new = dataclasses.replace(chain[-1], **{parts[-1]: value})
        except (TypeError, ValueError) as exc:
            raise ValueError(f"{name} = {value!r}: {exc}") from None
    # chain[i + 1] is chain[i].parts[i]: rebuild the frozen objects from the leaf up.
    for holder, attr in zip(reversed(chain[:-1]), reversed(parts[:-1]), strict=True):
        new = dataclasses.replace(holder, **{attr: new})
    assert isinstance(new, ControllerConfig)
    return new


def apply_settings(config: ControllerConfig, settings: Iterable[tuple[str, Any]]) -> ControllerConfig:
    """``config`` with each ``(name, value)`` set: features switched on first, then the values in
    order, features switched off last (a feature switched off stays off whatever else is set on
    it; a value set on a feature that is off and not switched on is an error).

    Raises
    ------
    ValueError
        One line naming the setting: unknown, of the wrong type, or out of range.
    """
    items = list(settings)

    def switch(kv: tuple[str, Any]) -> int:
        if not kv[0].endswith(".enabled"):
            return 1
        return 0 if kv[1] is True else 2

    ordered = sorted(items, key=switch)  # stable: the values keep their order
    for name, value in ordered:
        config = _set(config, name, value)
    return config


def canonical_settings(config: ControllerConfig) -> str:
    """``config`` as canonical JSON (sorted keys, floats by ``repr``): equal configs, equal text."""
    return json.dumps(dataclasses.asdict(config), sort_keys=True, default=repr, separators=(",", ":"))
