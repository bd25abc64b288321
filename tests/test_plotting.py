"""The reproduction's figures: every curve drawn, axes labelled, legends present."""

from __future__ import annotations

from sshc.plotting.figures import fig5_figure, frontier_figure
from sshc.scenarios.reproduce import ReproduceConfig, fig5_trajectories


def _frontier() -> dict:
    def curve(knob: str) -> dict:
        return {knob: [1.0, 2.0], "retained_fraction": [0.2, 0.6], "drift_rms": [0.05, 0.1]}

    return {
        "sshc": curve("q_p_scale"),
        "sshc_adaptive": curve("q_p_scale"),
        "inverse_feedback": curve("cutoff_hz"),
    }


def test_frontier_figure_draws_every_controller() -> None:
    fig = frontier_figure(_frontier(), 0.548)
    (ax,) = fig.axes
    labels = [line.get_label() for line in ax.lines]
    assert labels == ["SSHC", "SSHC, adaptive $Q_p$", "Inverse feedback (Eq. 3)"]
    assert ax.get_xlabel() and ax.get_ylabel() and ax.get_legend() is not None


def test_fig5_figure_has_a_column_per_controller_with_labelled_axes() -> None:
    trajectories = fig5_trajectories(ReproduceConfig(trials=1))
    fig = fig5_figure(trajectories, 0.548)
    top = fig.axes[: len(trajectories)]
    assert [ax.get_title() for ax in top] == [
        "SSHC",
        "SSHC, adaptive $Q_p$",
        "Integrator (Eq. 2)",
        "Inverse feedback (Eq. 3)",
    ]
    assert fig.axes[0].get_ylabel().startswith("finger position")
    assert all(ax.get_xlabel() == "time (s)" for ax in fig.axes[len(trajectories) :])
    # Three fingers' actual positions and commands per column, plus object limits.
    assert all(len(ax.lines) >= 6 for ax in top)
