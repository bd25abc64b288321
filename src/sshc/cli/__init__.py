"""Command-line interface: ``sshc reproduce``."""

from sshc.cli.main import main

__all__ = ["main"]
