"""The reproduction's figures: every curve drawn, axes labelled, legends present."""

from __future__ import annotations

import numpy as np
import pytest
from matplotlib.figure import Figure
from matplotlib.text import Annotation

from sshc.plotting.faults import fault_family_figure, fault_spans, shading_note
from sshc.plotting.figures import fig5_figure, frontier_figure
from sshc.plotting.hands import roc_curves_figure, synergy_ends_figure
from sshc.plotting.style import DOUBLE_COLUMN, MIN_FONT_PT, SINGLE_COLUMN, min_font_size
from sshc.scenarios.fault_study import FaultRun
from sshc.scenarios.faults import Blackout, FaultSpec, NaNRegion, Spikes
from sshc.scenarios.reproduce import ReproduceConfig, fig5_trajectories
from sshc.scenarios.simulate import Trajectory
from sshc.synergy.base import Box, SynergyMap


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
    assert ax.get_xlabel() and ax.get_ylabel() and len(fig.legends) == 1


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
    assert_printable(fig, DOUBLE_COLUMN)
    assert len(fig.legends) == 1  # one legend, outside the panels


def assert_printable(fig: Figure, width: float) -> None:
    """Drawn at its printed width, with no text under the minimum size."""
    assert fig.get_figwidth() == width
    assert min_font_size(fig) >= MIN_FONT_PT


class FingerMap(SynergyMap):
    """A one-dimensional map of 2 fingers x 3 joints with MPL-style names; one joint does not move."""

    joint_names = ("INDEX_MCP", "INDEX_PIP", "INDEX_DIP", "THUMB_CMC_FE", "THUMB_MCP", "THUMB_DIP")

    @property
    def n_controls(self) -> int:
        return 1

    @property
    def n_joints(self) -> int:
        return 6

    @property
    def control_box(self) -> Box:
        return Box.uniform(1, 0.0, 1.0)

    @property
    def joint_limits(self) -> Box:
        return Box.uniform(6, -0.2, 1.6)

    def __call__(self, p: np.ndarray) -> np.ndarray:
        return np.array([1.5, 1.0, 0.5, 0.8, 0.0, 0.3]) * p[0]


def test_frontier_labels_do_not_overlap_and_the_figure_fits_one_column() -> None:
    # Points close together, as at the low-drift end of the real frontier.
    frontier = {
        "sshc": {
            "q_p_scale": [1e-5, 3e-5, 1e-4],
            "retained_fraction": [0.42, 0.48, 0.9],
            "drift_rms": [0.033, 0.05, 0.11],
        },
        "sshc_adaptive": {
            "q_p_scale": [3e-6, 1e-5],
            "retained_fraction": [0.487, 0.47],
            "drift_rms": [0.052, 0.074],
        },
        "inverse_feedback": {
            "cutoff_hz": [0.05, 0.1],
            "retained_fraction": [0.27, 0.468],
            "drift_rms": [0.035, 0.069],
        },
    }
    fig = frontier_figure(frontier, 0.548)
    assert_printable(fig, SINGLE_COLUMN)
    renderer = fig.canvas.get_renderer()  # type: ignore[attr-defined]
    (ax,) = fig.axes
    boxes = [a.get_window_extent(renderer) for a in ax.texts if isinstance(a, Annotation)]
    assert len(boxes) == 7
    for i, a in enumerate(boxes):
        assert all(not a.overlaps(b) for b in boxes[i + 1 :])


def test_roc_curves_have_a_panel_per_finger_a_style_per_role_and_labelled_limits() -> None:
    fig = roc_curves_figure(FingerMap(), "test")
    assert_printable(fig, DOUBLE_COLUMN)
    titled = [ax for ax in fig.axes if ax.get_title()]
    assert [ax.get_title() for ax in titled] == ["index", "thumb"]
    legend = next(ax.get_legend() for ax in fig.axes if ax.get_legend() is not None)
    labels = [t.get_text() for t in legend.get_texts()]
    assert labels[:4] == ["MCP", "PIP", "DIP", "CMC_FE"]
    assert "joint limit (its colour)" in labels and "joint does not move" in labels
    styles = [
        (line.get_color(), line.get_linestyle())
        for line in titled[0].lines
        if line.get_label() in FingerMap.joint_names
    ]
    assert len(set(styles)) == len(styles) == 3
    # The thumb's MCP does not move: drawn grey, no limits.
    assert any(line.get_color() == "0.75" for line in titled[1].lines)


def test_synergy_ends_figure_fits_two_columns() -> None:
    class TwoDim(FingerMap):
        @property
        def n_controls(self) -> int:
            return 2

        @property
        def control_box(self) -> Box:
            return Box.uniform(2, -1.0, 1.0)

        def __call__(self, p: np.ndarray) -> np.ndarray:
            return np.array([1.5, 1.0, 0.5, 0.8, 0.0, 0.3]) * p[0] + 0.1 * p[1]

    fig = synergy_ends_figure(TwoDim(), "two")
    assert_printable(fig, DOUBLE_COLUMN)


def _trajectory(position: np.ndarray) -> Trajectory:
    t = np.arange(position.shape[0]) * 0.02
    q = np.zeros((t.shape[0], 3))
    return Trajectory(t, np.zeros_like(position), q, q, q, position)


@pytest.mark.parametrize(
    ("fault", "expected"),
    [(Blackout(1.0, 0.2), [(1.0, 1.2)]), (Spikes(0.01, 5.0), [])],
)
def test_fault_spans_of_timed_and_random_faults(fault: object, expected: list) -> None:
    traj = _trajectory(np.zeros((100, 2)))
    run = FaultRun(FaultSpec("f", "dropouts", fault, 1), traj, traj)  # type: ignore[arg-type]
    assert fault_spans(run) == expected


def test_map_fault_is_shaded_where_the_grasp_crosses_the_nan_region() -> None:
    # p1 ramps 0 -> 1 over 1 s in the clean run; the faulty (safe) run waits at the region's edge.
    p_clean = np.column_stack([np.linspace(0.0, 1.0, 51), np.zeros(51)])
    p_faulty = np.column_stack([np.minimum(p_clean[:, 0], 0.34), np.zeros(51)])
    spec = FaultSpec("g_nan_region", "map", NaNRegion(), 8)
    run = FaultRun(spec, _trajectory(p_clean), _trajectory(p_faulty))
    ((start, end),) = fault_spans(run)
    assert start == pytest.approx(0.35 - 0.02, abs=0.021) and end == pytest.approx(0.44, abs=0.021)
    fig = fault_family_figure("map", [run])
    assert_printable(fig, DOUBLE_COLUMN)
    assert "crosses the region where G is NaN" in shading_note([run])
    assert len(fig.axes[0].patches) == 1  # the shading is drawn
