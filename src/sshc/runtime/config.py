"""The runtime's configuration: one TOML file, validated with one-line errors naming the key.

Sections: ``[loop]`` (rate, duration, status line), ``[controller]`` (tuning), ``[synergy]`` (the
map), ``[link]`` (the hand), ``[source]`` (the command), ``[outlet]`` (LSL output) and
``[recording]``. :func:`default_config` gives every default; :func:`to_toml` writes a config back
(``sshc run --write-config``). :func:`build_synergy` and :func:`build_controller` are the one
place where the synergy space and the controller are made.
"""

from __future__ import annotations

import dataclasses
import math
import os
import tomllib
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

import numpy as np

from sshc.runtime.udp import parse_address
from sshc.synergy.base import SynergyMap

__all__ = [
    "ControllerSection",
    "LinkSection",
    "LoopSection",
    "OutletSection",
    "RecordingSection",
    "RuntimeConfig",
    "SourceSection",
    "SynergySection",
    "build_controller",
    "build_synergy",
    "config_from_dict",
    "default_config",
    "load_config",
    "override",
    "to_toml",
]

LINKS = ("vmpl", "kinematic", "mujoco")
SOURCES = ("scripted", "libemg", "lsl", "keyboard")
OBJECTS = ("grasp", "release", "none")


@dataclass(frozen=True)
class LoopSection:
    rate_hz: float = 50.0
    duration_s: float = 0.0
    status: bool = True
    status_interval_s: float = 1.0
    #: Track the controller's innovation diagnostics per tick (recorded, status, summary).
    nis: bool = True
    #: Do the controller's deferred work in the loop's idle time (sshc.runtime.idle).
    settle_idle: bool = True


@dataclass(frozen=True)
class ControllerSection:
    dt_s: float = 0.0
    feedback_sd: float = 0.05
    watchdog_s: float = 0.1
    max_command: float = 10.0
    #: A controller configuration file (``sshc.config``: tuning and features); "" for the defaults.
    config: str = ""


@dataclass(frozen=True)
class SynergySection:
    map: str = "roc:Cylindrical Grasp"
    file: str = "../shared/data/mpl_gen3_roc.xml"
    interpolation: str = "linear"


@dataclass(frozen=True)
class LinkSection:
    kind: str = "vmpl"
    arm: str = "right"
    command_to: str = ""
    percepts_on: str = ""
    arm_posture_deg: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0, 90.0, 0.0, 0.0, 0.0])
    stale_s: float = 0.1
    max_packets: int = 256
    object: str = "grasp"
    noise_sd: float = 0.05
    seed: int = 0


@dataclass(frozen=True)
class SourceSection:
    kind: str = "scripted"
    profile: str = "grasp-open"
    listen: str = "127.0.0.1:12346"
    n_outputs: int = 0
    outputs: list[int] = field(default_factory=list)
    gain: list[float] = field(default_factory=list)
    sign: list[float] = field(default_factory=list)
    deadband: list[float] = field(default_factory=list)
    hold_s: float = 0.05
    max_packets: int = 256
    stream_name: str = ""
    stream_type: str = ""
    resolve_s: float = 5.0
    keyboard_speed: float = 0.5


@dataclass(frozen=True)
class OutletSection:
    lsl: bool = False
    name: str = "sshc"


@dataclass(frozen=True)
class RecordingSection:
    path: str = ""
    flush_s: float = 1.0


@dataclass(frozen=True)
class RuntimeConfig:
    loop: LoopSection = field(default_factory=LoopSection)
    controller: ControllerSection = field(default_factory=ControllerSection)
    synergy: SynergySection = field(default_factory=SynergySection)
    link: LinkSection = field(default_factory=LinkSection)
    source: SourceSection = field(default_factory=SourceSection)
    outlet: OutletSection = field(default_factory=OutletSection)
    recording: RecordingSection = field(default_factory=RecordingSection)

    @property
    def dt(self) -> float:
        """The controller's sample interval, s: ``controller.dt_s``, or one loop period."""
        return self.controller.dt_s if self.controller.dt_s > 0 else 1.0 / self.loop.rate_hz

    def as_dict(self) -> dict[str, dict[str, Any]]:
        return {f.name: dataclasses.asdict(getattr(self, f.name)) for f in fields(self)}

    def command_address(self) -> tuple[str, int]:
        return _address(self.link.command_to, self.link.arm, 0, "link.command_to")

    def percept_address(self) -> tuple[str, int]:
        return _address(self.link.percepts_on, self.link.arm, 1, "link.percepts_on")


def _address(text: str, arm: str, which: int, key: str) -> tuple[str, int]:
    from sshc.runtime.vmpl import PORTS

    return parse_address(text, key) if text else ("127.0.0.1", PORTS[arm][which])


def default_config() -> RuntimeConfig:
    return RuntimeConfig()


def _coerce(key: str, value: Any, default: Any) -> Any:
    """``value`` checked against the type of ``default``; ValueError naming ``key``."""

    def bad(expected: str) -> ValueError:
        return ValueError(f"config: {key}: expected {expected}, got {value!r}")

    if isinstance(default, bool):
        if not isinstance(value, bool):
            raise bad("true or false")
        return value
    if isinstance(default, int):
        if isinstance(value, bool) or not isinstance(value, int):
            raise bad("a whole number")
        return value
    if isinstance(default, float):
        if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
            raise bad("a finite number")
        return float(value)
    if isinstance(default, str):
        if not isinstance(value, str):
            raise bad("a string")
        return value
    if isinstance(default, list):
        if not isinstance(value, list) or any(
            isinstance(v, bool) or not isinstance(v, int | float) for v in value
        ):
            raise bad("a list of numbers")
        if any(not math.isfinite(v) for v in value):
            raise bad("a list of finite numbers")
        return list(value)
    raise bad(type(default).__name__)  # pragma: no cover - every field has one of the types above


def _section(cls: type, name: str, data: Any) -> Any:
    if not isinstance(data, dict):
        raise ValueError(f"config: [{name}] must be a table, got {data!r}")
    defaults = cls()
    known = {f.name for f in fields(cls)}
    for key in data:
        if key not in known:
            raise ValueError(f"config: unknown key {name}.{key} (known: {', '.join(sorted(known))})")
    values = {k: _coerce(f"{name}.{k}", v, getattr(defaults, k)) for k, v in data.items()}
    if cls is SourceSection and "outputs" in values:
        if any(v != int(v) or v < 0 for v in values["outputs"]):
            got = data["outputs"]
            raise ValueError(f"config: {name}.outputs: expected indices (whole numbers >= 0), got {got!r}")
        values["outputs"] = [int(v) for v in values["outputs"]]
    return cls(**values)


def _check(config: RuntimeConfig) -> RuntimeConfig:
    def need(ok: bool, key: str, message: str) -> None:
        if not ok:
            raise ValueError(f"config: {key}: {message}")

    lp, c, s, ln, src, rec = (
        config.loop,
        config.controller,
        config.synergy,
        config.link,
        config.source,
        config.recording,
    )
    need(0 < lp.rate_hz <= 5000, "loop.rate_hz", f"must be in (0, 5000], got {lp.rate_hz}")
    need(lp.duration_s >= 0, "loop.duration_s", f"must be >= 0 (0: until stopped), got {lp.duration_s}")
    need(lp.status_interval_s > 0, "loop.status_interval_s", "must be > 0")
    need(c.dt_s >= 0, "controller.dt_s", f"must be >= 0 (0: one loop period), got {c.dt_s}")
    for key in ("feedback_sd", "watchdog_s", "max_command"):
        need(getattr(c, key) > 0, f"controller.{key}", f"must be > 0, got {getattr(c, key)}")
    if c.config:
        from sshc.config import read_controller_config

        try:
            read_controller_config(c.config)
        except ValueError as exc:
            need(False, "controller.config", str(exc))
    need(s.interpolation in ("linear", "pchip"), "synergy.interpolation", "must be 'linear' or 'pchip'")
    need(ln.kind in LINKS, "link.kind", f"must be one of {LINKS}, got {ln.kind!r}")
    need(ln.arm in ("right", "left"), "link.arm", f"must be 'right' or 'left', got {ln.arm!r}")
    config.command_address()
    config.percept_address()
    need(
        len(ln.arm_posture_deg) == 7, "link.arm_posture_deg", f"needs 7 angles, got {len(ln.arm_posture_deg)}"
    )
    need(ln.stale_s > 0, "link.stale_s", "must be > 0")
    need(ln.max_packets >= 1, "link.max_packets", "must be >= 1")
    need(ln.object in OBJECTS, "link.object", f"must be one of {OBJECTS}, got {ln.object!r}")
    need(ln.noise_sd >= 0, "link.noise_sd", "must be >= 0")
    need(ln.seed >= 0, "link.seed", "must be >= 0")
    need(src.kind in SOURCES, "source.kind", f"must be one of {SOURCES}, got {src.kind!r}")
    parse_address(src.listen, "source.listen")
    need(src.n_outputs >= 0, "source.n_outputs", "must be >= 0 (0: one per control dimension)")
    need(src.hold_s > 0, "source.hold_s", "must be > 0")
    need(src.max_packets >= 1, "source.max_packets", "must be >= 1")
    need(src.resolve_s > 0, "source.resolve_s", "must be > 0")
    need(src.keyboard_speed > 0, "source.keyboard_speed", "must be > 0")
    need(
        not (src.kind == "lsl" and not (src.stream_name or src.stream_type)),
        "source.stream_name",
        "an LSL source needs stream_name or stream_type",
    )
    need(rec.flush_s > 0, "recording.flush_s", "must be > 0")
    return config


def config_from_dict(data: dict[str, Any]) -> RuntimeConfig:
    """A validated config from nested tables (missing keys take their defaults)."""
    sections = {f.name: f for f in fields(RuntimeConfig)}
    for name in data:
        if name not in sections:
            raise ValueError(f"config: unknown section [{name}] (known: {', '.join(sections)})")
    defaults = RuntimeConfig()
    kwargs = {name: _section(type(getattr(defaults, name)), name, data.get(name, {})) for name in sections}
    return _check(RuntimeConfig(**kwargs))


def load_config(path: str | os.PathLike[str]) -> RuntimeConfig:
    """Read and validate a TOML config; ``ValueError`` naming the file and the key."""
    where = os.fspath(path)
    try:
        with open(path, "rb") as fh:
            data = tomllib.load(fh)
    except OSError as exc:
        raise ValueError(f"{where}: cannot read ({exc.strerror})") from None
    except tomllib.TOMLDecodeError as exc:
        raise ValueError(f"{where}: not valid TOML ({exc})") from None
    try:
        return config_from_dict(data)
    except ValueError as exc:
        raise ValueError(f"{where}: {exc}") from None


def override(config: RuntimeConfig, assignments: dict[str, Any]) -> RuntimeConfig:
    """``config`` with ``{"section.key": value}`` replaced, validated again."""
    data = config.as_dict()
    for dotted, value in assignments.items():
        section, sep, key = dotted.partition(".")
        if not sep or section not in data:
            raise ValueError(f"config: {dotted}: expected SECTION.KEY")
        data[section][key] = value
    return config_from_dict(data)


def _toml_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int | float):
        return repr(value)
    if isinstance(value, str):
        return '"' + value.replace("\\", "\\\\").replace('"', '\\"') + '"'
    return "[" + ", ".join(_toml_value(v) for v in value) + "]"


def to_toml(config: RuntimeConfig) -> str:
    """The config as TOML text that :func:`load_config` reads back to the same config."""
    lines = ["# sshc run configuration (sshc run --config FILE); see docs/runtime.md"]
    for name, section in config.as_dict().items():
        lines += ["", f"[{name}]"]
        lines += [f"{key} = {_toml_value(value)}" for key, value in section.items()]
    return "\n".join(lines) + "\n"


def build_synergy(config: RuntimeConfig) -> SynergyMap:
    """The synergy space of ``[synergy]``: ``roc:NAME[,NAME...]`` superposed ROC tables of ``file``."""
    from sshc.scenarios.tasks import parse_synergy_spec
    from sshc.synergy.roc import CombinedRocSynergy, read_roc_tables

    s = config.synergy
    try:
        spec = parse_synergy_spec(s.map)
    except ValueError as exc:
        raise ValueError(f"config: synergy.map: {exc}") from None
    if spec.kind != "roc":
        raise ValueError(f"config: synergy.map: the MPL runtime needs a 'roc:' map, got {s.map!r}")
    if not Path(s.file).is_file():
        raise ValueError(f"config: synergy.file: no such file {s.file!r}")
    tables = read_roc_tables(s.file)
    missing = [n for n in spec.tables if n not in tables]
    if missing:
        raise ValueError(f"config: synergy.map: no ROC table named {missing} in {s.file}")
    return CombinedRocSynergy([tables[n] for n in spec.tables], s.interpolation)  # type: ignore[arg-type]


def build_controller(config: RuntimeConfig, synergy: SynergyMap) -> Any:
    """The controller the runtime runs: the one place to change it.

    It is the project's default controller with every safeguard on (fault handling, gating, the
    command watchdog, output guards, and both restarts), used only through ``reset``,
    ``step(feedback, command)``, ``position``, ``synergy`` and ``summary()``; NaN inputs are missing.
    """
    from sshc import FaultHandling, SSHController, default_params
    from sshc.controllers.sshc import feature_set
    from sshc.synergy.limited import JointLimitedSynergy

    c = config.controller
    g = JointLimitedSynergy(synergy)
    if not c.config:
        params = default_params(g, feedback_variance=c.feedback_sd**2, dt=config.dt)
        faults = FaultHandling(watchdog_s=c.watchdog_s, max_command=c.max_command)
        return SSHController(params, features=feature_set(faults=faults))
    # The file's tuning and features; the watchdog and the command bound are the runtime's own.
    import dataclasses

    from sshc.config import read_controller_config

    file = read_controller_config(c.config)
    params = file.params(g, feedback_variance=c.feedback_sd**2, dt=config.dt)
    features = tuple(
        dataclasses.replace(f, watchdog_s=c.watchdog_s, max_command=c.max_command)
        if isinstance(f, FaultHandling)
        else f
        for f in file.features()
    )
    return SSHController(params, features=features)


def arm_posture_rad(config: RuntimeConfig) -> np.ndarray:
    return np.deg2rad(np.asarray(config.link.arm_posture_deg, dtype=np.float64))
