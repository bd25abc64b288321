"""Scenarios: closed-loop simulation, the paper's experiment and its metrics."""

from sshc.scenarios.simulate import Push, Scenario, Trajectory, simulate

__all__ = ["Push", "Scenario", "Trajectory", "simulate"]
