"""The real-time runtime: the SSHC between a decoder and a hand, at a fixed rate.

- :mod:`~sshc.runtime.loop`: the loop (:class:`Runtime`), deadline scheduling, status and summary;
  :mod:`~sshc.runtime.timing`: latency, jitter and overrun statistics.
- :mod:`~sshc.runtime.protocols`: the two device protocols (a command source, a hand link) and
  the packet counts every device keeps.
- Hand links: :mod:`~sshc.runtime.vmpl` (the vMPL wire format), :mod:`~sshc.runtime.links` (the
  vMPL over UDP; an in-process plant), :mod:`~sshc.runtime.vmpl_sim` (the limb side, for testing
  without Unity), :mod:`~sshc.runtime.plants` (the project's MPL hands).
- Command sources: :mod:`~sshc.runtime.libemg` (LibEMG's UDP text stream), :mod:`~sshc.runtime.lsl`
  (Lab Streaming Layer inlet and outlet), :mod:`~sshc.runtime.sources` (scripted, keyboard),
  :mod:`~sshc.runtime.mapping` (decoder outputs to control-space velocities).
- :mod:`~sshc.runtime.config` (the TOML configuration, :func:`build_controller`),
  :mod:`~sshc.runtime.session` (a session from a configuration), :mod:`~sshc.runtime.recording`
  and :mod:`~sshc.runtime.replay` (per-tick recordings and their offline replay).
"""

from sshc.runtime.config import RuntimeConfig, build_controller, build_synergy, default_config, load_config
from sshc.runtime.loop import Runtime
from sshc.runtime.protocols import CommandSource, HandLink, PacketCounts

__all__ = [
    "CommandSource",
    "HandLink",
    "PacketCounts",
    "Runtime",
    "RuntimeConfig",
    "build_controller",
    "build_synergy",
    "default_config",
    "load_config",
]
