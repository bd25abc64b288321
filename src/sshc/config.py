"""A controller configuration in one human-readable file (TOML): the filter's tuning and its features.

Written by :func:`write_controller_config`, read by :func:`read_controller_config` (one-line errors
naming the file and the key), used by every command's ``--config FILE``::

    [filter]                  # default_params: the noise variance comes from the hand or command
    q_p_scale = 0.0001        # position process noise, relative to the paper's noise variance 0.3
    q_v = 0.01                # velocity process noise, (units/s)^2
    r_c = 0.01                # command noise, (units/s)^2
    transition = "shift"      # or "paper" (Eq. 17 as printed)
    d_f = 1                   # feedback delay, samples
    d_c = 3                   # control delay, samples
    r_f = 0.0025              # optional: feedback noise variance, or one per joint [v0, v1, ...]

    [fault_handling]          # each feature: enabled, then its settings
    enabled = true
    watchdog_s = 0.1
    ...

``r_f`` (unset by default) fixes the controller's feedback noise ``R_f`` (``sshc fit-noise
--write-config`` writes it): one variance for every joint, or a list with one per joint. When it
is set, :meth:`ControllerConfig.params` uses it instead of the feedback variance a command gives,
and ``q_p_scale`` is relative to it (to the mean of a list); the simulation studies, which set
``R_f`` from their plant's ``--noise-sd``, refuse a file that sets it. A key that is not known, a
value of the wrong type or out of range is an error: nothing is guessed. This module reads and
writes files only; the controllers are built by the callers (:meth:`ControllerConfig.features`,
:meth:`ControllerConfig.params`).
"""

from __future__ import annotations

import dataclasses
import math
import os
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from sshc.estimation.defaults import DEFAULT_Q_P_SCALE, DEFAULT_Q_V, DEFAULT_R_C, default_params
from sshc.estimation.model import TRANSITIONS, SSHCParams
from sshc.features.adaptive import AdaptiveProcessNoise
from sshc.features.base import Feature
from sshc.features.faults import FaultHandling
from sshc.features.gating import Gating
from sshc.features.push import PushRestart
from sshc.features.rest import RestHold
from sshc.features.sets import feature_set
from sshc.features.stall import StallRestart
from sshc.synergy.base import SynergyMap

__all__ = [
    "ControllerConfig",
    "FilterSettings",
    "read_controller_config",
    "read_toml",
    "write_controller_config",
]


@dataclass(frozen=True)
class FilterSettings:
    """The tuning of :func:`~sshc.estimation.defaults.default_params`.

    ``r_f``: the feedback noise variance (one, or a tuple with one per joint); None (the
    default) takes the variance the command gives.
    """

    q_p_scale: float = DEFAULT_Q_P_SCALE
    q_v: float = DEFAULT_Q_V
    r_c: float = DEFAULT_R_C
    transition: str = "shift"
    d_f: int = 1
    d_c: int = 3
    r_f: float | tuple[float, ...] | None = None

    def __post_init__(self) -> None:
        if self.transition not in TRANSITIONS:
            raise ValueError(f"transition: must be one of {TRANSITIONS}, got {self.transition!r}")
        if self.r_f is not None:
            object.__setattr__(self, "r_f", _variances(self.r_f, "r_f"))


def _variances(value: object, where: str) -> float | tuple[float, ...]:
    """A positive finite variance, or a non-empty tuple of them, or a one-line error."""
    items = list(value) if isinstance(value, (list, tuple)) else [value]
    if not items:
        raise ValueError(f"{where}: expected a variance or a list of one per joint, got []")
    out = []
    for item in items:
        if isinstance(item, bool) or not isinstance(item, (int, float)):
            raise ValueError(f"{where}: expected positive numbers, got {item!r}")
        if not (math.isfinite(item) and item > 0):
            raise ValueError(f"{where}: variances must be finite and > 0, got {item!r}")
        out.append(float(item))
    return tuple(out) if isinstance(value, (list, tuple)) else out[0]


#: The features a file can switch and set, in their canonical order: (table, settings class).
_FEATURES: tuple[tuple[str, type], ...] = (
    ("fault_handling", FaultHandling),
    ("stall_restart", StallRestart),
    ("push_restart", PushRestart),
    ("rest_hold", RestHold),
    ("adaptive_noise", AdaptiveProcessNoise),
)


@dataclass(frozen=True)
class ControllerConfig:
    """What a configuration file says: the filter's tuning and each feature (None: off)."""

    filter: FilterSettings = field(default_factory=FilterSettings)
    fault_handling: FaultHandling | None = field(default_factory=FaultHandling)
    stall_restart: StallRestart | None = field(default_factory=StallRestart)
    push_restart: PushRestart | None = None
    rest_hold: RestHold | None = field(default_factory=RestHold)
    adaptive_noise: AdaptiveProcessNoise | None = None

    def features(self) -> tuple[Feature, ...]:
        """The features in their canonical order (the project's default with the defaults)."""
        return feature_set(
            faults=self.fault_handling or False,
            stall=self.stall_restart or False,
            push=self.push_restart or False,
            adaptive=self.adaptive_noise or False,
            rest=self.rest_hold or False,
        )

    def changed(self) -> tuple[str, ...]:
        """The settings this file sets away from the defaults, by name (``filter.q_p_scale``, a
        feature table such as ``rest_hold``), in the file's order."""
        default = ControllerConfig()
        out = [
            f"filter.{f.name}"
            for f in dataclasses.fields(FilterSettings)
            if getattr(self.filter, f.name) != getattr(default.filter, f.name)
        ]
        return (*out, *(name for name, _ in _FEATURES if getattr(self, name) != getattr(default, name)))

    def check_applies(self, command: str, applies: tuple[str, ...]) -> None:
        """A one-line error naming what this file sets that ``command`` does not apply: each of
        ``applies`` is a setting (``filter.q_v``) or a whole table (``filter``, ``rest_hold``)."""
        ignored = [
            name for name in self.changed() if name not in applies and name.split(".")[0] not in applies
        ]
        if ignored:
            raise ValueError(
                f"--config: {command} does not apply {', '.join(ignored)}: remove from the file what "
                f"it does not apply (it applies {', '.join(applies)})"
            )

    #: What ``sshc reproduce`` applies of a file (``sshc evaluate``: all but the transition).
    STUDY_APPLIES = (
        "filter.q_p_scale",
        "filter.q_v",
        "filter.r_c",
        "filter.transition",
        "filter.d_f",
        "filter.d_c",
        "fault_handling",
        "stall_restart",
        "push_restart",
        "rest_hold",
    )

    def study_settings(self) -> dict[str, Any]:
        """The fields of a study's config (``ReproduceConfig``, ``EvaluateConfig``) this sets.

        Raises
        ------
        ValueError
            If the file sets ``filter.r_f``: a study's controller takes ``R_f`` from its plant's noise.
        """
        f = self.filter
        if f.r_f is not None:
            raise ValueError(
                "filter.r_f: this study sets the controller's R_f from its plant's --noise-sd; "
                "remove r_f from the file (q_p_scale, q_v and r_c apply as they are)"
            )
        return {
            "q_p_scale": f.q_p_scale,
            "q_v": f.q_v,
            "r_c": f.r_c,
            "fault_handling": self.fault_handling or False,
            "stall_restart": self.stall_restart or False,
            "push_restart": self.push_restart or False,
            "rest_hold": self.rest_hold or False,
        }

    def check_delays(self, d_f: int, d_c: int, hand: str) -> None:
        """A one-line error unless the file's delays are the hand's (``d_f``, ``d_c``)."""
        if (self.filter.d_f, self.filter.d_c) != (d_f, d_c):
            raise ValueError(
                f"filter.d_f, filter.d_c: {hand} has d_f = {d_f}, d_c = {d_c}; "
                f"the file says {self.filter.d_f}, {self.filter.d_c}"
            )

    def params(self, synergy: SynergyMap, *, feedback_variance: float, dt: float = 0.02) -> SSHCParams:
        """:func:`~sshc.estimation.defaults.default_params` with this tuning.

        With ``filter.r_f`` set, ``R_f`` is its diagonal and ``feedback_variance`` is not used.

        Raises
        ------
        ValueError
            If ``filter.r_f`` has a list whose length is not the map's number of joints.
        """
        f = self.filter
        per_joint = None
        if isinstance(f.r_f, tuple):
            if len(f.r_f) != synergy.n_joints:
                raise ValueError(f"filter.r_f: {len(f.r_f)} variances, the map has {synergy.n_joints} joints")
            per_joint = np.array(f.r_f)
            feedback_variance = float(np.mean(per_joint))
        elif f.r_f is not None:
            feedback_variance = f.r_f
        params = default_params(
            synergy,
            feedback_variance=feedback_variance,
            q_p_scale=f.q_p_scale,
            q_v=f.q_v,
            r_c=f.r_c,
            transition=f.transition,  # type: ignore[arg-type]
            dt=dt,
            d_f=f.d_f,
            d_c=f.d_c,
        )
        return params if per_joint is None else dataclasses.replace(params, r_f=np.diag(per_joint))


def _settings(cls: type, table: dict[str, Any], where: str) -> Any:
    """``cls(**table)`` with every key known and typed as the class's default, or a one-line error."""
    defaults = cls()
    names = {f.name for f in dataclasses.fields(cls)}
    values: dict[str, Any] = {}
    for key, value in table.items():
        if key not in names:
            raise ValueError(f"{where}.{key}: unknown key; known: {sorted(names)}")
        default = getattr(defaults, key)
        if key == "gating":
            values[key] = _switch(Gating, value, f"{where}.gating")
            continue
        if key == "r_f":
            values[key] = _variances(value, f"{where}.{key}")
            continue
        if key == "stuck_samples":
            if isinstance(value, bool) or not isinstance(value, int):
                raise ValueError(f"{where}.{key}: expected an integer (0: off), got {value!r}")
            values[key] = None if value == 0 else value
            continue
        if isinstance(default, bool) != isinstance(value, bool) or (
            isinstance(default, (int, float)) and not isinstance(value, (int, float))
        ):
            raise ValueError(f"{where}.{key}: expected {type(default).__name__}, got {value!r}")
        if isinstance(default, float) and not isinstance(default, bool):
            value = float(value)
        values[key] = value
    try:
        return cls(**values)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{where}: {exc}") from None


def _switch(cls: type, table: object, where: str) -> Any:
    """A feature table: ``enabled`` (default true) and the settings; None when disabled."""
    if not isinstance(table, dict):
        raise ValueError(f"{where}: expected a table, got {table!r}")
    table = dict(table)
    enabled = table.pop("enabled", True)
    if not isinstance(enabled, bool):
        raise ValueError(f"{where}.enabled: expected true or false, got {enabled!r}")
    settings = _settings(cls, table, where)
    return settings if enabled else None


def read_toml(path: str | os.PathLike[str]) -> dict[str, Any]:
    """The tables of a TOML file.

    Raises
    ------
    ValueError
        One line naming the file: unreadable, not UTF-8 or not valid TOML.
    """
    where = os.fspath(path)
    try:
        return tomllib.loads(Path(path).read_text(encoding="utf-8"))
    except OSError as exc:
        raise ValueError(f"{where}: cannot read ({exc.strerror})") from None
    except UnicodeDecodeError:
        raise ValueError(f"{where}: not UTF-8 text") from None
    except tomllib.TOMLDecodeError as exc:
        raise ValueError(f"{where}: not valid TOML ({exc})") from None


def read_controller_config(path: str | os.PathLike[str]) -> ControllerConfig:
    """Read a :class:`ControllerConfig` from a TOML file; missing tables keep their defaults.

    Raises
    ------
    ValueError
        One line naming the file and the key for anything unreadable, unknown or invalid.
    """
    where = os.fspath(path)
    data = read_toml(path)
    known = {"filter", *(name for name, _ in _FEATURES)}
    for key in data:
        if key not in known:
            raise ValueError(f"{where}: unknown table [{key}]; known: {sorted(known)}")
    try:
        values: dict[str, Any] = {}
        if "filter" in data:
            if not isinstance(data["filter"], dict):
                raise ValueError("filter: expected a table")
            values["filter"] = _settings(FilterSettings, data["filter"], "filter")
        for name, cls in _FEATURES:
            if name in data:
                values[name] = _switch(cls, data[name], name)
        return ControllerConfig(**values)
    except ValueError as exc:
        raise ValueError(f"{where}: {exc}") from None


def _toml_value(value: object) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return f'"{value}"'
    if isinstance(value, float):
        return repr(value)
    if isinstance(value, (tuple, list)):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    return str(value)


def _table(name: str, settings: Any, enabled: bool | None) -> list[str]:
    lines = [f"[{name}]"]
    if enabled is not None:
        lines.append(f"enabled = {_toml_value(enabled)}")
    nested = []
    for f in dataclasses.fields(settings):
        value = getattr(settings, f.name)
        if f.name == "gating":
            nested.append((f"{name}.gating", value))
            continue
        if f.name == "stuck_samples":
            value = 0 if value is None else value
        if value is None:  # unset (TOML has no null): the key is left out
            continue
        lines.append(f"{f.name} = {_toml_value(value)}")
    for sub, value in nested:
        lines += ["", *_table(sub, Gating() if value is None else value, value is not None)]
    return lines


def write_controller_config(config: ControllerConfig, path: str | os.PathLike[str]) -> None:
    """Write ``config`` as TOML that :func:`read_controller_config` reads back to an equal config."""
    lines = [
        "# sshc controller configuration (read with --config FILE)",
        "",
        *_table("filter", config.filter, None),
    ]
    for name, cls in _FEATURES:
        settings = getattr(config, name)
        lines += ["", *_table(name, cls() if settings is None else settings, settings is not None)]
    Path(path).write_text("\n".join(lines) + "\n", encoding="utf-8")
