"""The paper's experiment end to end: every scenario, every controller, several seeded trials.

Computation only: figures live in :mod:`sshc.plotting`, files and printing in :mod:`sshc.cli`.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import asdict, dataclass
from functools import partial

import numpy as np

from sshc._validate import as_nonnegative_int, as_positive
from sshc.controllers.base import Controller
from sshc.controllers.integrator import IntegratorController
from sshc.controllers.inverse_feedback import InverseFeedbackController
from sshc.controllers.sshc import SSHController
from sshc.estimation.defaults import DEFAULT_Q_P_SCALE, DEFAULT_Q_V, DEFAULT_R_C, default_params
from sshc.estimation.model import TRANSITIONS, Transition
from sshc.plants.kinematic import KinematicHand, paper_hand
from sshc.scenarios import paper
from sshc.scenarios.simulate import Scenario, Trajectory, simulate
from sshc.synergy.linear import LinearSynergy, paper_synergy

__all__ = [
    "CONTROLLERS",
    "ReproduceConfig",
    "fig5_trajectories",
    "make_controllers",
    "run_frontier",
    "run_scenarios",
]

CONTROLLERS = ("sshc", "integrator", "inverse_feedback")
SCENARIO_IDS = {"fig5": 1, "release": 2, "along": 3, "off": 4, "hold_noise": 5, "free": 6, "frontier": 7}


@dataclass(frozen=True)
class ReproduceConfig:
    """Settings of one reproduction; all of them go into ``metrics.json``.

    ``noise_sd`` is the plant's feedback noise standard deviation (default ``sqrt(0.3)``: the
    paper's ``N(0, 0.3)`` read as a variance); the SSHC's ``R_f`` is its square.
    """

    seed: int = 0
    trials: int = 5
    noise_sd: float = float(np.sqrt(0.3))
    transition: Transition = "shift"
    q_p_scale: float = DEFAULT_Q_P_SCALE
    q_v: float = DEFAULT_Q_V
    r_c: float = DEFAULT_R_C
    inverse_cutoff_hz: float = 1.0

    def __post_init__(self) -> None:
        as_nonnegative_int("seed", self.seed)
        if as_nonnegative_int("trials", self.trials) < 1:
            raise ValueError("trials: must be >= 1")
        if not np.isfinite(self.noise_sd) or self.noise_sd <= 0:
            raise ValueError(f"noise_sd: must be a finite number > 0, got {self.noise_sd!r}")
        if self.transition not in TRANSITIONS:
            raise ValueError(f"transition: must be one of {TRANSITIONS}, got {self.transition!r}")
        for name in ("q_p_scale", "q_v", "r_c", "inverse_cutoff_hz"):
            as_positive(name, getattr(self, name))

    def as_dict(self) -> dict[str, object]:
        return asdict(self)


def make_controllers(
    config: ReproduceConfig,
    synergy: LinearSynergy | None = None,
    *,
    q_p_scale: float | None = None,
    cutoff_hz: float | None = None,
) -> dict[str, Controller]:
    """The SSHC and both baselines for ``synergy`` (the paper's map by default)."""
    g = synergy if synergy is not None else paper_synergy()
    params = default_params(
        g,
        feedback_variance=config.noise_sd**2,
        q_p_scale=config.q_p_scale if q_p_scale is None else q_p_scale,
        q_v=config.q_v,
        r_c=config.r_c,
        transition=config.transition,
    )
    return {
        "sshc": SSHController(params),
        "integrator": IntegratorController(g),
        "inverse_feedback": InverseFeedbackController(
            g, cutoff_hz=config.inverse_cutoff_hz if cutoff_hz is None else cutoff_hz
        ),
    }


def _rng(config: ReproduceConfig, scenario: str, trial: int, variant: int = 0) -> np.random.Generator:
    # One independent stream per (seed, scenario, variant, trial), shared by all controllers.
    return np.random.default_rng([config.seed, SCENARIO_IDS[scenario], variant, trial])


def _trials(
    config: ReproduceConfig,
    controller: Controller,
    plant: KinematicHand,
    scenario: Scenario,
    key: str,
    metrics: Callable[[Trajectory], dict[str, float]],
    variant: int = 0,
) -> list[dict[str, float]]:
    return [
        metrics(simulate(controller, plant, scenario, _rng(config, key, t, variant)))
        for t in range(config.trials)
    ]


def _summarise(rows: list[dict[str, float]]) -> dict[str, float]:
    """Mean and sample standard deviation of each metric over trials (NaN-aware: a trial in
    which an event never happened is counted in ``*_missing``)."""
    out: dict[str, float] = {}
    for key in rows[0]:
        values = np.array([r[key] for r in rows], dtype=np.float64)
        finite = values[np.isfinite(values)]
        out[key] = float(finite.mean()) if finite.size else float("nan")
        out[f"{key}_sd"] = float(finite.std(ddof=1)) if finite.size > 1 else 0.0
        if finite.size < values.size:
            out[f"{key}_missing"] = float(values.size - finite.size)
    return out


def _latency_metric(traj: Trajectory, hold_s: float) -> dict[str, float]:
    return {f"latency_s_T{hold_s:g}": paper.release_latency(traj, hold_s)}


def _scenario_metrics(config: ReproduceConfig, controller: Controller) -> dict[str, dict[str, float]]:
    g = controller.synergy
    plant = paper_hand(noise_sd=config.noise_sd)
    quiet = paper_hand(noise_sd=0.0)
    out: dict[str, dict[str, float]] = {}
    out["fig5"] = _summarise(_trials(config, controller, plant, paper.fig5(), "fig5", paper.fig5_metrics))

    release: dict[str, float] = {}
    for i, hold in enumerate(paper.RELEASE_HOLD_TIMES):
        rows = _trials(
            config,
            controller,
            plant,
            paper.release(hold),
            "release",
            partial(_latency_metric, hold_s=hold),
            variant=i,
        )
        release |= _summarise(rows)
    release["latency_s"] = max(release[f"latency_s_T{h:g}"] for h in paper.RELEASE_HOLD_TIMES)
    out["release"] = release

    d_along = paper.push_direction_along()
    along = _summarise(
        _trials(
            config, controller, plant, paper.along(), "along", lambda tr: paper.retained_metrics(tr, d_along)
        )
    )
    along_quiet = _summarise(
        _trials(
            config,
            controller,
            quiet,
            paper.along(),
            "along",
            lambda tr: paper.retained_metrics(tr, d_along),
            variant=1,
        )
    )
    out["along"] = {
        "retained_fraction": along["fraction"],
        "retained_fraction_sd": along["fraction_sd"],
        "retained_fraction_noise_free": along_quiet["fraction"],
    }
    normal = paper.manifold_normal(g, paper.HALF_CLOSED)
    off = _summarise(
        _trials(config, controller, plant, paper.off(g), "off", lambda tr: paper.retained_metrics(tr, normal))
    )
    out["off"] = {
        "residual_fraction": off["fraction"],
        "residual_fraction_sd": off["fraction_sd"],
        "return_time_s": off["return_time_s"],
        "return_time_s_sd": off["return_time_s_sd"],
    } | ({"return_time_s_missing": off["return_time_s_missing"]} if "return_time_s_missing" in off else {})
    out["hold_noise"] = _summarise(
        _trials(
            config,
            controller,
            plant,
            paper.hold_noise(),
            "hold_noise",
            lambda tr: paper.hold_noise_metrics(tr, g),
        )
    )
    out["free"] = _summarise(
        _trials(config, controller, plant, paper.free(), "free", lambda tr: paper.free_metrics(tr, g))
    )
    return out


def run_scenarios(config: ReproduceConfig) -> dict[str, dict[str, dict[str, float]]]:
    """``{SCENARIO: {CONTROLLER: {METRIC: value}}}`` for scenarios 1-6, mean and ``_sd`` over trials."""
    per_controller = {name: _scenario_metrics(config, ctl) for name, ctl in make_controllers(config).items()}
    scenarios = next(iter(per_controller.values())).keys()
    return {s: {name: per_controller[name][s] for name in per_controller} for s in scenarios}


FRONTIER_Q_P_SCALES = (1e-5, 3e-5, 1e-4, 3e-4, 1e-3, 3e-3)
FRONTIER_CUTOFFS_HZ = (0.05, 0.1, 0.2, 0.5, 1.0, 2.0, 5.0)


def _frontier_point(config: ReproduceConfig, controller: Controller) -> tuple[float, float]:
    g = controller.synergy
    plant = paper_hand(noise_sd=config.noise_sd)
    d_along = paper.push_direction_along()
    retained = _summarise(
        _trials(
            config,
            controller,
            plant,
            paper.along(),
            "frontier",
            lambda tr: paper.retained_metrics(tr, d_along),
        )
    )["fraction"]
    drift = _summarise(
        _trials(
            config,
            controller,
            plant,
            paper.hold_noise(),
            "frontier",
            lambda tr: paper.hold_noise_metrics(tr, g),
            variant=1,
        )
    )["drift_rms"]
    return retained, drift


def run_frontier(config: ReproduceConfig) -> dict[str, dict[str, object]]:
    """Scenario 7: ``drift_rms`` against ``retained_fraction`` while sweeping the SSHC's position
    process noise and the inverse-feedback cutoff.

    ``comparison`` interpolates the SSHC's drift at each inverse-feedback point's retained
    fraction (within the SSHC's swept range) and reports the ratio ``drift_sshc / drift_if``;
    ``sshc_dominates`` is true when every such ratio is below 1.
    """
    sshc_pts = [
        _frontier_point(config, make_controllers(config, q_p_scale=s)["sshc"]) for s in FRONTIER_Q_P_SCALES
    ]
    if_pts = [
        _frontier_point(config, make_controllers(config, cutoff_hz=c)["inverse_feedback"])
        for c in FRONTIER_CUTOFFS_HZ
    ]
    s_ret, s_drift = np.array(sshc_pts).T
    order = np.argsort(s_ret)
    ratios = []
    for ret, drift in if_pts:
        if s_ret.min() <= ret <= s_ret.max():
            ratios.append(float(np.interp(ret, s_ret[order], s_drift[order]) / drift))
    return {
        "sshc": {
            "q_p_scale": list(FRONTIER_Q_P_SCALES),
            "retained_fraction": s_ret.tolist(),
            "drift_rms": s_drift.tolist(),
        },
        "inverse_feedback": {
            "cutoff_hz": list(FRONTIER_CUTOFFS_HZ),
            "retained_fraction": [p[0] for p in if_pts],
            "drift_rms": [p[1] for p in if_pts],
        },
        "comparison": {
            "drift_ratio_at_equal_retained": ratios,
            "sshc_dominates": bool(ratios) and all(r < 1.0 for r in ratios),
        },
    }


def fig5_trajectories(config: ReproduceConfig) -> dict[str, Trajectory]:
    """The first trial of ``fig5`` for each controller, for the figure."""
    plant = paper_hand(noise_sd=config.noise_sd)
    return {
        name: simulate(ctl, plant, paper.fig5(), _rng(config, "fig5", 0))
        for name, ctl in make_controllers(config).items()
    }
