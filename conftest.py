"""Collection settings: the doctest pass over ``src/sshc`` skips what needs a missing optional extra."""

from __future__ import annotations

try:
    import gymnasium  # noqa: F401
except ImportError:
    collect_ignore_glob = ["src/sshc/envs/*"]
