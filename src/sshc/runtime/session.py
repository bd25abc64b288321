"""A session from a configuration: the source, the link, the recorder, the outlet, the loop."""

from __future__ import annotations

import os
import time
from pathlib import Path
from typing import Any

from sshc import __version__
from sshc.runtime.config import RuntimeConfig, arm_posture_rad, build_controller, build_synergy
from sshc.runtime.links import PlantLink, VmplLink
from sshc.runtime.loop import Runtime
from sshc.runtime.mapping import CommandMap
from sshc.runtime.plants import make_plant
from sshc.runtime.protocols import CommandSource, HandLink
from sshc.runtime.recording import Recorder
from sshc.runtime.udp import parse_address
from sshc.synergy.base import SynergyMap

__all__ = ["build_link", "build_mapping", "build_session", "build_source", "resolved"]


def resolved(config: RuntimeConfig) -> RuntimeConfig:
    """``config`` with the synergy file made absolute (so a recording names it from anywhere)."""
    from sshc.runtime.config import override

    return override(config, {"synergy.file": os.path.abspath(config.synergy.file)})


def build_mapping(config: RuntimeConfig, m: int) -> CommandMap:
    """The decoder-to-velocity map of ``[source]``; empty lists take one output per dimension."""
    s = config.source
    k = s.n_outputs or m
    outputs = tuple(s.outputs) if s.outputs else tuple(range(m))
    if len(outputs) != m:
        raise ValueError(f"config: source.outputs: {len(outputs)} entries, the synergy space has M={m}")

    def per_dim(name: str, default: float) -> tuple[float, ...]:
        values = getattr(s, name)
        if values and len(values) != m:
            raise ValueError(f"config: source.{name}: {len(values)} entries, the synergy space has M={m}")
        return tuple(float(v) for v in values) if values else (default,) * m

    try:
        return CommandMap(k, outputs, per_dim("gain", 1.0), per_dim("sign", 1.0), per_dim("deadband", 0.0))
    except ValueError as exc:
        raise ValueError(f"config: source.{exc}") from None


def build_source(config: RuntimeConfig, g: SynergyMap) -> CommandSource:
    from sshc.runtime import sources

    s, m = config.source, g.n_controls
    if s.kind == "scripted":
        if s.profile == "grasp-open":
            return sources.ScriptedSource(sources.grasp_open_profile(m, config.dt))
        return sources.ScriptedSource(sources.read_profile_csv(s.profile, m, config.dt))
    if s.kind == "keyboard":
        return sources.KeyboardSource(m, speed=s.keyboard_speed)
    mapping = build_mapping(config, m)
    if s.kind == "libemg":
        from sshc.runtime.libemg import LibEmgSource

        return LibEmgSource(
            mapping, parse_address(s.listen, "source.listen"), hold_s=s.hold_s, max_packets=s.max_packets
        )
    from sshc.runtime.lsl import LslSource

    return LslSource(
        mapping, name=s.stream_name, stream_type=s.stream_type, resolve_s=s.resolve_s, hold_s=s.hold_s
    )


def build_link(config: RuntimeConfig, g: SynergyMap) -> HandLink:
    ln = config.link
    if ln.kind == "vmpl":
        return VmplLink(
            config.command_address(),
            config.percept_address(),
            arm_posture_rad(config),
            stale_s=ln.stale_s,
            max_packets=ln.max_packets,
        )
    plant, first = make_plant(
        g, physics=ln.kind == "mujoco", obj=ln.object, noise_sd=ln.noise_sd, seed=ln.seed, dt=config.dt
    )
    return PlantLink(plant, first)


def build_session(
    config: RuntimeConfig, *, source: CommandSource | None = None, link: HandLink | None = None
) -> Runtime:
    """The loop of ``config`` (devices may be given instead of built); opens the recording."""
    g = build_synergy(config)
    controller = build_controller(config, g)
    made: list[Any] = []
    try:
        if source is None:
            source = build_source(config, g)
            made.append(source)
        if link is None:
            link = build_link(config, g)
            made.append(link)
        outlet = None
        if config.outlet.lsl:
            from sshc.runtime.lsl import LslOutlet

            outlet = LslOutlet(config.outlet.name, g.n_joints, g.n_controls, config.loop.rate_hz)
            made.append(outlet)
        recorder = None
        if config.recording.path:
            path = Path(time.strftime(config.recording.path.replace("{time}", "%Y%m%d-%H%M%S")))
            meta = {
                "sshc_version": __version__,
                "config": resolved(config).as_dict(),
                "joint_names": list(g.joint_names),
                "n_controls": g.n_controls,
                "n_joints": g.n_joints,
                "started_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
            }
            recorder = Recorder(path, meta, g.n_controls, g.n_joints, flush_s=config.recording.flush_s)
        return Runtime(
            controller,
            source,
            link,
            rate_hz=config.loop.rate_hz,
            recorder=recorder,
            outlet=outlet,
            track_nis=config.loop.nis,
            settle_idle=config.loop.settle_idle,
        )
    except Exception:
        for device in made:
            device.close()
        raise
