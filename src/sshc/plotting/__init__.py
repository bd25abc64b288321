"""Figures: pure functions from computed results to matplotlib figures (no files, no simulation)."""

from sshc.plotting.figures import fig5_figure, frontier_figure

__all__ = ["fig5_figure", "frontier_figure"]
